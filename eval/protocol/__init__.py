"""``repadapt-experiment``: the paper's protocol end to end (section 5), with its baselines."""
