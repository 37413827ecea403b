"""Force estimation (paper §III-B, eq. 10-12)."""
