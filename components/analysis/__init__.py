"""Design-analysis tools on the component models (thesis Chapters 4-6)."""
