"""Reports and plots (matplotlib is imported inside the functions)."""
