"""The published evaluation protocol (the MLOII paper's): its operators and the trials each
drives. The defaults of every command and training phase that drives trials; constants only,
so the CLI can read them without importing numpy."""

PROTOCOL_OPERATORS = ("p1", "p2", "p3", "p4")
PROTOCOL_TRIALS_PER_OPERATOR = 5
