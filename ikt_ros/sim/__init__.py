"""Synthetic robots that produce raw sensor streams and write bags."""
