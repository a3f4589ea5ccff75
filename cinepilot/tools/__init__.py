"""Command-line tools other than the daemon. Each exposes add_arguments() and run()."""
