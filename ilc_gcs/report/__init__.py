"""Reports of a learning run: per-iteration tables (Table 5-1) and PNG figures (Figs. 5-5, 5-6, 5-8)."""
