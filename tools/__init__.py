"""Developer tooling outside the library: headless-Chromium screenshots of replays and diagrams."""
