"""The paper's numbers (Römer et al., 2024) that our tables stand beside."""

# Paper Table III (obstacle-free / dynamic): success rate and mean timesteps, projection, B 16,
# s 100 (docs/protocol.md).
PAPER_TABLE_III = {
    ("point_mass", "states"): {"empty": (0.99, 20.4), "dynamic": (0.89, 31.8)},
    ("point_mass", "states-actions"): {"empty": (0.99, 18.4), "dynamic": (0.79, 36.6)},
    ("quadrotor2d", "states"): {"empty": (0.90, 71.5), "dynamic": (0.63, 105.6)},
    ("quadrotor2d", "states-actions"): {"empty": (0.87, 71.0), "dynamic": (0.61, 114.0)},
}
