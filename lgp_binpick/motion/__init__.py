"""Motion layer: sampling seeds, trajectory optimisation (CasADi), retiming (TOPPRA)."""
