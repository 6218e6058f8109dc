"""``make bench``: run every benchmark and print its figures."""

from benchmarks import bench_generator

if __name__ == "__main__":
    bench_generator.main()
