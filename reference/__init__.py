"""Independent reference models of the two-tube CTR (no physics code shared with ``ctr_fmu``)."""
