"""Independent references (integration, expm, shooting, NumPy truth models) and `apogen validate`."""
