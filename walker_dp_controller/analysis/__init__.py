"""Offline analyses of the policies: figures, comparisons, closed loops, robustness."""
