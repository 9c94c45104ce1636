"""`mjspace paper`: the paper's experiments, their claims, figures and the report."""
