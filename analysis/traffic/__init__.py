"""Cut-in events of traffic runs: extraction, replay, the study's prediction and their scores."""
