"""The `aa` command line: annotate assets, run the graph, inspect and replay bags."""
