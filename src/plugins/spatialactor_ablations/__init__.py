"""First-party plugin: the ablation toggles of the paper's ablation table."""
