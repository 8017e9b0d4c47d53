"""The `coachlab` command line: the one package that imports both core and server."""
