"""The command line (`torchflow ...`) and the jobs behind it: the demo, benchmarks and the accuracy report."""
