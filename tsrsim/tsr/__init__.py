"""Tethered space robot (TSR, SPEC 1): the derived reduced model in xi = (l, alpha, psi)."""
