"""Developer tools outside the training core: throughput benchmarks."""
