"""Task files beyond the single-constraint experiments: fig11.yaml, the peg-in-hole strategy (hil/fig11.py)."""
