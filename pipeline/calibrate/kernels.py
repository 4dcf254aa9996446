"""Warp kernels of the rock laboratory: the normal force each rigid wall carries.

The wall reduction mirrors the disc-segment contact of :mod:`pipeline.fault.kernels`, whose
segment geometry it uses (a disc overlapping a segment is pushed off it by ``K_r^- (R - d)``);
walls of the laboratory are frictionless, so the normal force is the whole wall force. One thread per wall sums over the
discs in index order: the result is deterministic (no float atomics). Only Warp 1.5.1 API.
"""

import warp as wp

from pipeline.fault.kernels import closest_on_segment

wp.set_module_options({"enable_backward": False})


@wp.func
def segment_distance(p: wp.vec2d, a: wp.vec2d, b: wp.vec2d) -> wp.float64:
    """Distance [m] from ``p`` to the closest point of segment ``ab`` (``a`` if it has no length)."""
    s = wp.max(closest_on_segment(p, a, b), wp.float64(0.0))
    d = p - (a + (b - a) * s)
    return wp.sqrt(wp.dot(d, d))


@wp.kernel
def wall_normal_forces(
    x: wp.array(dtype=wp.vec2d),
    radius: wp.array(dtype=wp.float64),
    stiffness: wp.array(dtype=wp.float64),
    wall_p0: wp.array(dtype=wp.vec2d),
    wall_p1: wp.array(dtype=wp.vec2d),
    n: int,
    force: wp.array(dtype=wp.float64),
    contacts: wp.array(dtype=wp.int32),
):
    """Sum of the disc-wall normal forces [N/m] and the number of discs touching, per wall."""
    k = wp.tid()
    a = wall_p0[k]
    b = wall_p1[k]
    total = wp.float64(0.0)
    count = int(0)  # noqa: UP018 (a typed, mutable Warp variable)
    for i in range(n):
        gap = segment_distance(x[i], a, b) - radius[i]
        if gap < wp.float64(0.0):
            total = total - stiffness[i] * gap
            count = count + 1
    force[k] = total
    contacts[k] = count
