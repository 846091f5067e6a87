"""Optimal-control baselines of chapter 4 (CasADi Opti and IPOPT): the plans the fast methods
are measured against."""
