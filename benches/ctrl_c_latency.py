"""How soon Ctrl-C stops a long ``Estimator.estimate_batch`` (docs/INFERENCE.md).

    .venv/bin/python benches/ctrl_c_latency.py [--batch-size 4] [--repeats 3]

Sends SIGINT to the main thread one second into a 200-pair batch (400 distinct images, the
embedded model) and prints when ``KeyboardInterrupt`` arrived.
"""

import argparse
import signal
import threading
import time

import numpy as np

from relpose import _relpose


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--batch-size", type=int, default=4)
    p.add_argument("--repeats", type=int, default=3)
    a = p.parse_args()
    est = _relpose.Estimator(None, batch_size=a.batch_size, method="cnn")
    base = np.random.default_rng(0).integers(0, 255, size=(9, 48, 64, 3), dtype=np.uint8)
    views = [base[k % 9] for k in range(400)]  # distinct objects: each is encoded
    pairs = [(views[k], views[k + 1]) for k in range(0, 399, 2)]
    main_thread = threading.main_thread().ident
    assert main_thread is not None
    for _ in range(a.repeats):
        timer = threading.Timer(1.0, signal.pthread_kill, (main_thread, signal.SIGINT))
        start = time.perf_counter()
        timer.start()
        try:
            est.estimate_batch(pairs)
            print(f"not interrupted (finished after {time.perf_counter() - start:.2f} s)")
        except KeyboardInterrupt:
            print(f"KeyboardInterrupt {time.perf_counter() - start - 1.0:.3f} s after SIGINT")
        finally:
            timer.cancel()


if __name__ == "__main__":
    main()
