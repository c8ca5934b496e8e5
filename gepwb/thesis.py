"""Floor 1: the numbers the thesis publishes (Toğun 2010), in one place, as printed.

Every table and figure that gepwb sets beside its own results reads them here: the steady-state
ranges (Table 8.1), the ANN and GEP scores (Tables 8.2, 8.5), GEP's settings (Table 8.4), the
printed ANN weights (§8.2.1.3), the Hammerstein model and MSE tables (Tables 8.6-8.8), the
sigmoidnet, FFNN, Elman and RBF tables (Tables 8.10-8.13) and the §7.5 uncertainty analysis.
What the thesis gets wrong about them is said in the report's audit (and design notes), not
corrected here: these are the printed values.
"""

from __future__ import annotations

# ----------------------------------------------------------------------------- steady state
#: Table 8.1: ranges of the steady-state data as printed, (min, max)
TABLE_8_1 = {"spark_advance_deg": (0, 10), "throttle_pct": (50, 100),
             "speed_rpm": (1500, 3500), "torque_nm": (40.7, 92.8),
             "bsfc_g_per_kwh": (248.41, 458.49)}
#: Tables 8.2 and 8.5 as printed: (model, target, split) -> {score: value}
PUBLISHED_STEADY = {
    ("ANN", "torque_nm", "test"): {"R": 0.99505, "MSE": 0.002, "MAPE": 1.74},
    ("ANN", "torque_nm", "train"): {"R": 0.9997, "MSE": 0.0001, "MAPE": 0.2912},
    ("ANN", "bsfc_g_per_kwh", "test"): {"R": 0.98331, "MSE": 0.0005, "MAPE": 2.7588},
    ("ANN", "bsfc_g_per_kwh", "train"): {"R": 0.9971, "MSE": 0.0001, "MAPE": 1.0186},
    ("GEP", "torque_nm", "train"): {"R": 0.9878, "MSE": 3.5719, "MAE": 1.5749},
    ("GEP", "torque_nm", "test"): {"R": 0.9869, "MSE": 4.1878, "MAE": 1.6592},
    ("GEP", "bsfc_g_per_kwh", "train"): {"R": 0.9744, "MSE": 148.441, "MAE": 9.6672},
    ("GEP", "bsfc_g_per_kwh", "test"): {"R": 0.9855, "MSE": 167.985, "MAE": 10.838},
}
#: Table 8.4's function set: + - * / power exp ln log sqrt X^2 X^3 1/X
THESIS_FUNCTIONS = "+,-,*,/,pow,exp,ln,log10,sqrt,sq,cube,inv"
#: Table 8.4's operator rates
THESIS_RATES = {"mutation": 0.044, "inversion": 0.1, "one_point": 0.3, "two_point": 0.3,
                "gene_recombination": 0.1, "gene_transposition": 0.1}

# ----------------------------------------------------------------------------- §8.2.1.3
# The ANN's coefficients as printed: hidden-to-output weights, output bias, and rows
# (a_SA, a_TP, a_N, c) of U_j = a_SA*SA + a_TP*TP + a_N*N + c on raw SA (deg), TP (%), N (rpm).

THESIS_TORQUE_SCALE = 30.0
THESIS_TORQUE_W2 = (0.7479, 0.6726, 3.0776, 0.7687, 0.6354, -1.5951, -0.3399, 0.5024, -0.2028,
                    1.9807, -3.1996, -0.1289, 0.1742)  # fmt: skip
THESIS_TORQUE_B2 = -0.3153
THESIS_TORQUE_U = (
    (-1.2725, 0.1925, -0.0034, 11.8911),
    (-1.741, -0.1166, -0.00064, 27.5182),
    (0.0061, -0.0932, 0.0023, 3.597),
    (1.64, -0.0867, 0.001, -4.9378),
    (-0.343, 0.2451, 0.002, -15.8767),
    (0.0533, -0.1257, 0.002, -0.4814),
    (-0.8738, 0.4051, -0.0049, -5.5608),
    (2.4591, -0.1951, 0.0032, 5.0804),
    (-0.6457, 0.2505, 0.0032, -28.016),
    (-0.0365, -0.2125, -0.0033, 30.006),
    (0.013, -0.1984, 0.0015, 12.8857),
    (0.7099, -0.1447, -0.0069, 24.1371),
    (0.1032, 0.0824, -0.0052, 9.4364),
)

THESIS_BSFC_SCALE = 500.0
THESIS_BSFC_W2 = (-0.0417, -0.0597, 0.0831, -0.1335, 0.1716, -0.1525, 0.0784, 0.0279, 0.0659,
                  0.1134, -0.0224, -0.1295, -0.3636, 0.2162, 0.3334)  # fmt: skip
THESIS_BSFC_B2 = 0.7102
THESIS_BSFC_U = {  # U_12 is missing from the thesis
    1: (0.1653, 0.1768, -0.005, -9.222),
    2: (-0.3659, 0.1835, 0.0057, -18.5103),
    3: (-0.7941, 0.2073, 0.0018, -13.0825),
    4: (-0.2102, 0.0125, 0.0063, -11.3466),
    5: (-1.4948, 0.0218, 0.005, -2.7369),
    6: (-0.857, 0.0686, 0.0049, -12.0769),
    7: (1.1732, -0.1451, 0.003, -5.6508),
    8: (0.6916, 0.0152, 0.0053, -19.3996),
    9: (0.9153, 0.144, 0.0042, -24.4002),
    10: (1.3535, 0.1177, 0.0027, -13.664),
    11: (-0.2564, 0.071, -0.0053, 10.0671),
    13: (0.7501, 0.0331, 0.0041, -13.0804),
    14: (1.1861, -0.1221, -0.0012, 12.5888),
    15: (-0.8518, 0.0531, 0.0041, -15.8735),
}

# ----------------------------------------------------------------------------- dynamics
#: Table 8.6 (Hammerstein, n = 2, na = 4, nb = 3 with b_0..b_3)
TABLE_8_6 = {
    "a": [-1.1935, 0.1138, 0.0635, -0.0791],
    "b": [0.0708, 0.0707, 0.0707, 0.0708],
    "gamma_2": -12.4e-3,
}
#: Table 8.7 (na = nb = 1..7, n = 2) and Table 8.8 (polynomial order 2..4, na = 4): MSE
TABLE_8_7 = (151.312, 129.072, 31.28, 17.782, 20.127, 22.939, 23.124)
TABLE_8_8 = {2: {"MSE": 17.782, "gamma": [-0.0124]},
             3: {"MSE": 5.891e3, "gamma": [-0.0853, 0.0014]},
             4: {"MSE": 6.908e15, "gamma": [22.6186, -1.664, 0.0269]}}
#: Table 8.10 (sigmoidnet NARX, order 1..7): MSE
TABLE_8_10 = (42.596, 39.362, 38.513, 37.008, 36.644, 48.513, 81.156)
#: Tables 8.11 (FFNN) and 8.12 (Elman): R by (nu = ny, hidden units)
_GRID = [(m, h) for m in (2, 3, 4) for h in (7, 8, 9, 10)]
TABLE_8_11 = dict(zip(_GRID, (0.98403, 0.98418, 0.9841, 0.98481, 0.9851, 0.9855, 0.9856,
                              0.9865, 0.9854, 0.9861, 0.9868, 0.9871), strict=True))
TABLE_8_12 = dict(zip(_GRID, (0.98777, 0.98843, 0.98852, 0.98942, 0.98936, 0.98958, 0.98962,
                              0.98981, 0.99085, 0.99143, 0.99158, 0.99172), strict=True))
#: Table 8.13: (model, split) -> {R, MSE, MAPE} as printed (MSE on normalised data)
TABLE_8_13 = {
    ("ffnn", "train"): {"R": 0.98742, "MSE": 0.00019, "MAPE": 1.6708},
    ("ffnn", "test"): {"R": 0.97317, "MSE": 0.00049, "MAPE": 2.2111},
    ("rbf", "train"): {"R": 0.97846, "MSE": 0.00036, "MAPE": 2.3236},
    ("rbf", "test"): {"R": 0.97727, "MSE": 0.00042, "MAPE": 2.4624},
    ("elman", "train"): {"R": 0.99172, "MSE": 0.00013, "MAPE": 1.3457},
    ("elman", "test"): {"R": 0.97812, "MSE": 0.00040, "MAPE": 1.9483},
}

# ----------------------------------------------------------------------------- §7.5
#: §7.5's printed uncertainties (%), at the operating points of Table 8.1
TABLE_7_2 = {"torque_nm": 0.17, "power_kw": 0.53, "bsfc_g_kwh": 0.54}
THESIS_W_V = 0.0025  # "w_T in Equation 7.5 was selected as 0.0025" (the 0.25 % FS as a fraction)
THESIS_W_N = 0.5  # tachometer uncertainty (§7.5), read as rpm
THESIS_W_M = 0.1  # "weighing machine with sensitivity of +-0.1 g" (§7.5)
