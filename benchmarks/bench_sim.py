"""Simulator throughput (`voxtaichi.throughput`, also `python cli.py bench`):

    python -m benchmarks.bench_sim [--threads 1] [--sizes 1,64,1024] [--precisions f64]
"""

from voxtaichi.throughput import main

if __name__ == "__main__":
    main()
