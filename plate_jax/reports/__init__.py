"""How results are shown: markdown tables (tables.py) and figures (figures.py, with matplotlib)."""
