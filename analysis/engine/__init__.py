"""The exact engine: the follower's delay equation solved exactly (superposition, method of steps, bounded law, replay), its outcome and TTC."""
