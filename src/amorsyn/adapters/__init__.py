"""Adapters: other projects' problem collections as amorsyn problems (each behind its own extra)."""
