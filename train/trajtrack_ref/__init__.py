"""PyTorch reference models of TrajTrack (used for golden fixtures and training)."""
