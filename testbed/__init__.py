"""testbed: a reproducible testbed for recognising a teleoperator's navigational intent."""

__version__ = "0.1.0"
