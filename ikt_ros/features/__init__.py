"""Pure feature functions: audio (log-mel histogram) and haptic (temporal binning)."""
