"""Advisors judged on recorded frames: `codriver-car judge` (docs/recordings.md)."""
