"""Derivations (SymPy only): pure functions from a model to expressions, the IR and the registry."""
