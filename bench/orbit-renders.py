"""Times repeated renders of one volume and transfer function from views around an orbit (an
animation, an interactive session): what the cell mask kept on the volume, and when it is
built, is worth to such a session. A timing harness, not a test.

    python bench/orbit-renders.py N VIEWS    # Marschner–Lobb N³ → 512², peaks of width 0.002
"""

import sys
import time

from harness import peaks_tf

import raysplit as rs


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 256
    views = int(sys.argv[2]) if len(sys.argv) > 2 else 12
    vol = rs.marschner_lobb(n)
    tf = peaks_tf(0.002)  # the harness's narrow peaks
    times = []
    for i in range(views):
        cam = rs.Camera.orbit(vol, yaw=30 + 10 * i, pitch=25, width=512, height=512)
        t0 = time.perf_counter()
        rs.render(vol, tf, cam)
        times.append(time.perf_counter() - t0)
    print(f"{n}³, {views} views, seconds per view:", " ".join(f"{t:.3f}" for t in times))


if __name__ == "__main__":
    main()
