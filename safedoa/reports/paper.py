"""The paper's published numbers, for comparison next to what the library computes.

Sources: the text of Section XI (P, c2_max, c1, c2), Table I (verification times of the neural
conditions), and the authors' verification specifications for their networks
(reference/README.md: the box X, c2 and the levels a, b, w2 they ask about).
Nothing here is used to compute a result; notebooks and tests print or compare against it.
"""

PUBLISHED = {
    "van_der_pol": {"P": [[16.3896, -5.57015], [-5.57015, 11.4027]], "c2_max": 85.43, "c1": 1.78, "c2": 11.14},
    "two_machine": {"P": [[21.9377, 10.8408], [10.8408, 33.6321]], "c1": 0.21, "c2": 0.86},
    "power_4d": {"c1": 1.34, "c2": 140.625},
}

# Table I: seconds to verify the neural Lyapunov function's conditions
TABLE_I = {
    "van_der_pol": {"dReal (2x Xeon 8480+, 24 cores)": 401.69, "alpha-beta-CROWN (H100 GPU)": 358.05},
    "two_machine": {"dReal (2x Xeon 8480+, 24 cores)": 3490.81, "alpha-beta-CROWN (H100 GPU)": 295.06},
}

# the authors' specifications beside their networks (reference README)
AUTHOR_SPECS = {
    "van_der_pol": {"box": [(-2.5, 2.5), (-3.5, 3.5)], "c2": 11.140286311416503,
                    "a": 0.224609375, "b": 0.2265625, "w2": 0.732421875},
    "two_machine": {"box": [(-1.0, 1.5), (-1.5, 1.0)], "c2": 0.8591392713297208,
                    "a": 0.126953125, "b": 0.126953125, "w2": 0.478515625},
    "power_4d": {"box": [(-3.5, 3.5)] * 4, "c2": 15.967041254043579,
                 "a": 0.009765625, "b": 0.009765625, "w2": 0.1},
}
