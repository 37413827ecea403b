"""Shared plumbing: typed config I/O, user errors, atomic files, summary tables."""
