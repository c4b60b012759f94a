"""Figures (matplotlib, no files written): comparison, envelope, events, reproduction, stability."""
