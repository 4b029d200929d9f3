"""Plots and result adapters for the design-analysis tools of components.analysis."""
