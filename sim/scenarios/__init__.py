"""One short module per scenario; each defines one env class."""
