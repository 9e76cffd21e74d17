"""Studies built from many simulations: robustness (Table 3), effort sweeps."""
