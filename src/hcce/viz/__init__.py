"""Figures and reports (DESIGN §1). matplotlib is imported lazily inside each function."""
