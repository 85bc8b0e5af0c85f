"""The published evaluation protocol (the MLOII paper's): its operators and the trials each
drives. The defaults of every command and training phase that drives trials; constants only,
so the CLI can read them without importing numpy."""

PROTOCOL_OPERATORS = ("p1", "p2", "p3", "p4")
PROTOCOL_TRIALS_PER_OPERATOR = 5
# Bounds a typo in a count would cross: far beyond any real run, and still a plan that fits in
# memory (1e20 trials never get planned). For every option and estimator parameter that counts
# trials, and the trees of a learned estimator's forest.
MAX_TRIALS = 100_000
MAX_TREES = 10_000
# A training seed is the forest's random_state, which scikit-learn takes up to 2**32 - 1
# (evaluation seeds are hashed, so any size serves them).
MAX_SEED = 2**32 - 1
# Estimators update at DEFAULT_RATE (Hz) unless --rate says otherwise (the papers give no rate),
# and learned estimators' training rows are taken at it. A rate below MIN_RATE has no update
# period to speak of; simulated trials have a state every control tick, SIM_RATE (1 / sim.CONTROL_DT).
DEFAULT_RATE = 10.0
MIN_RATE = 0.01
SIM_RATE = 50.0
