"""Evaluation: the gap protocol, scoring, the runner and the report."""
