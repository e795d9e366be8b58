"""Orchestrator (process wiring instead of launch files), MCAP recorder, replay, report."""
