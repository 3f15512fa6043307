"""Co-simulation of FMI 2.0 co-simulation FMUs (generic master in :mod:`tdpa.master`)."""
