"""Design-analysis tools on the component models (issue 7)."""
