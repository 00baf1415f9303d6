"""Input readers: MCAP and CSV logs to per-pad force streams."""
