"""The repadapt policy: repetition-based task adaptation for imitation learning (Sensors 2022)."""
