"""Reproduction of the paper's Section 4 and the realistic-sensing study."""
