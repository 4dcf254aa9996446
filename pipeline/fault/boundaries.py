"""Rigid boundary segments with prescribed motion (docs/design.md §4.1, Boundaries).

A segment's end points move linearly with the fault slip ``s`` (metres along the fault):
``p0(s) = a0 + b0 s`` and ``p1(s) = a1 + b1 s``; the material of the segment moves with
velocity ``w * ds/dt`` (what the friction sees). A segment whose length grows with the slip
(the exposed footwall fault plane) is expressed the same way. Any other block kinematics
can be written as such a list of segments.

Loading ramp
------------
The slip rate starts at zero and reaches ``rate`` over ``ramp_time`` T along a half cosine,
``ds/dt = rate (1 - cos(pi t / T)) / 2`` for ``t < T`` and ``rate`` after it, so velocity and
acceleration are continuous (a sudden start at the full rate sends a stress wave of about
``rho c rate`` through the cover, which breaks weak bonds). The slip is its integral,

``s(t) = rate (t / 2 - T / (2 pi) sin(pi t / T))`` for ``t < T``, ``rate (t - T / 2)`` after,

evaluated at the step times ``t = c tau`` (:func:`ramp_slip`, with T in steps; the
integration kernel evaluates the same formula from the device step counter, so a CUDA
graph replays it correctly). With ``T = 0`` it is ``s = c rate tau``, bit for bit the
unramped loading.

A vertex shared by two segments at a convex corner (seen from the discs) belongs to one
segment only (``skip_start``/``skip_end`` on the other), so a disc touching the corner
feels one contact, not two.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

Vec = tuple[float, float]


@dataclass(frozen=True)
class Segment:
    """One rigid line segment whose end points move linearly with the slip.

    Parameters
    ----------
    name : str
        Label (diagnostics).
    a0, b0 : (float, float)
        Start point at zero slip [m] and its rate of change with slip [m/m].
    a1, b1 : (float, float)
        End point at zero slip [m] and its rate of change with slip [m/m].
    w : (float, float)
        Material velocity per unit slip rate (unit vector of the block's motion, or 0).
    skip_start, skip_end : bool
        Whether the start/end vertex is left to the neighbouring segment.
    """

    name: str
    a0: Vec
    b0: Vec
    a1: Vec
    b1: Vec
    w: Vec = (0.0, 0.0)
    skip_start: bool = False
    skip_end: bool = False

    def endpoints(self, slip: float) -> tuple[Vec, Vec]:
        """End points [m] at fault slip ``slip`` [m]."""
        p0 = (self.a0[0] + self.b0[0] * slip, self.a0[1] + self.b0[1] * slip)
        p1 = (self.a1[0] + self.b1[0] * slip, self.a1[1] + self.b1[1] * slip)
        return p0, p1


@dataclass(frozen=True)
class Boundaries:
    """A set of rigid segments, their slip rate and friction.

    Parameters
    ----------
    segments : tuple of Segment
        At most 32.
    rate : float
        Slip rate [m/s] while the boundaries move (faulting phase), once the ramp is over.
    friction_static, friction_dynamic : float
        Coulomb coefficients of the disc-segment contacts.
    ramp_time : float
        Duration T [s] of the half-cosine ramp of the slip rate from 0 to ``rate`` at the
        start of the motion (0: the full rate at once).
    """

    segments: tuple[Segment, ...]
    rate: float = 0.0
    friction_static: float = 0.3
    friction_dynamic: float = 0.3
    ramp_time: float = 0.0

    def __post_init__(self) -> None:
        if len(self.segments) > 32:
            raise ValueError(f"at most 32 boundary segments, got {len(self.segments)}")
        if not (math.isfinite(self.ramp_time) and self.ramp_time >= 0.0):
            raise ValueError(f"ramp_time must be a finite number >= 0, got {self.ramp_time}")

    @property
    def speed_per_slip(self) -> float:
        """Largest end-point displacement per unit slip (for the neighbour skin check)."""
        best = 0.0
        for seg in self.segments:
            best = max(best, math.hypot(*seg.b0), math.hypot(*seg.b1))
        return best


def ramp_slip(steps: float | np.ndarray, ds: float, ramp_steps: float) -> float | np.ndarray:
    """Slip [m] after ``steps`` steps of the ramped loading (module docstring).

    Parameters
    ----------
    steps : float or ndarray
        Steps c since the motion began.
    ds : float
        Slip per step at the full rate, ``rate * tau`` [m].
    ramp_steps : float
        Ramp duration in steps, ``T / tau`` (0: none).

    Returns
    -------
    float or ndarray
        ``ds (c / 2 - N / (2 pi) sin(pi c / N))`` for ``c < N``, ``ds (c - N / 2)`` after.
    """
    c = np.asarray(steps, dtype=np.float64)
    n = float(ramp_steps)
    after = (c - 0.5 * n) * ds
    if n > 0.0:
        ramp = (0.5 * c - n / (2.0 * math.pi) * np.sin(math.pi * np.minimum(c, n) / n)) * ds
        after = np.where(c < n, ramp, after)
    return after if np.ndim(after) else float(after)


def steps_to_slip(slip: float, ds: float, ramp_steps: float) -> int:
    """The first step count at which :func:`ramp_slip` reaches ``slip`` (to 1e-9 of a full-rate step).

    ``ceil(slip / ds + N / 2 - 1e-9)`` past the ramp; within it, by bisection (the slip
    grows monotonically).
    """
    n = float(ramp_steps)
    target = slip / ds - 1e-9  # in full-rate steps
    if target <= 0.0:
        return 0
    if target >= 0.5 * n:
        return int(math.ceil(target + 0.5 * n))
    lo, hi = 0, int(math.ceil(n))  # ramp_slip(lo) < slip <= ramp_slip(hi)
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if ramp_slip(mid, 1.0, n) >= target:
            hi = mid
        else:
            lo = mid
    return hi


def _mirror(seg: Segment, width: float) -> Segment:
    """Mirror a segment about x = width / 2 (keeping the disc side consistent)."""

    def px(p: Vec) -> Vec:
        return (width - p[0], p[1])

    def vx(p: Vec) -> Vec:
        return (-p[0], p[1])

    return Segment(seg.name, px(seg.a0), vx(seg.b0), px(seg.a1), vx(seg.b1), vx(seg.w), seg.skip_start, seg.skip_end)


def fault_boundaries(
    width: float,
    height: float,
    x0: float,
    dip: float,
    dip_direction: str = "right",
    direction: str = "normal",
    rate: float = 1.0,
    friction: float = 0.3,
    wall_height: float | None = None,
    ramp_time: float = 0.0,
) -> Boundaries:
    """The rigid boundaries of a basement fault under a box of discs.

    The left wall (x = 0) and the footwall base (z = 0 on the footwall side of ``x0``) are
    fixed; the hanging-wall base and the far wall move along the slip vector (normal:
    down-dip; reverse: up-dip). The fault plane through (x0, 0) at ``dip`` is a segment
    from (x0, 0) to the hanging-wall base corner: for a normal fault it is the exposed
    footwall face (fixed material), for a reverse fault the hanging-wall face (moving).
    With ``dip_direction='left'`` everything is mirrored about the domain centre.

    Parameters
    ----------
    width, height : float
        Domain size [m]; z is up, the base is z = 0.
    x0 : float
        Where the fault meets the base [m].
    dip : float
        Dip angle [degrees] in (0, 90].
    dip_direction : {'right', 'left'}
        Side of ``x0`` on which the hanging wall lies.
    direction : {'normal', 'reverse'}
        Sense of motion of the hanging wall.
    rate : float
        Slip rate along the fault [m/s].
    friction : float
        Static and dynamic friction coefficient of the segments.
    wall_height : float, optional
        Height of the side walls [m] (default: twice the domain height).
    ramp_time : float
        Duration of the half-cosine ramp of the slip rate at the start [s] (:class:`Boundaries`).

    Returns
    -------
    Boundaries
    """
    if dip_direction not in ("right", "left"):
        raise ValueError(f"dip_direction must be 'right' or 'left', not {dip_direction!r}")
    if direction not in ("normal", "reverse"):
        raise ValueError(f"direction must be 'normal' or 'reverse', not {direction!r}")
    top = 2.0 * height if wall_height is None else wall_height
    if dip_direction == "left":
        x0 = width - x0
    rad = math.radians(dip)
    cos = 0.0 if abs(math.cos(rad)) < 1e-15 else math.cos(rad)
    sense = 1.0 if direction == "normal" else -1.0
    u = (sense * cos, -sense * math.sin(rad))  # hanging-wall motion per unit slip
    zero = (0.0, 0.0)
    normal = direction == "normal"
    # Vertex ownership: normal fault, the footwall corner (x0, 0) is convex and belongs to
    # the footwall base; the hanging-wall corner is concave. Reverse: the hanging-wall
    # corner at the top of its face is convex and belongs to the hanging-wall base; the
    # wedge at (x0, 0) is concave. At zero slip the two bases meet in a line at (x0, 0)
    # and exactly one of them owns the shared vertex.
    segs = [
        Segment("left_wall", (0.0, top), zero, (0.0, 0.0), zero),
        Segment("footwall_base", (0.0, 0.0), zero, (x0, 0.0), zero, skip_end=not normal),
        # from (x0, 0) to the hanging-wall base corner; its length grows with the slip:
        # normal, the exposed footwall face (fixed); reverse, the hanging-wall face (moving)
        Segment(
            "fault_plane", (x0, 0.0), zero, (x0, 0.0), u, zero if normal else u, skip_start=normal, skip_end=not normal
        ),
        Segment("hangingwall_base", (x0, 0.0), u, (width, 0.0), u, u, skip_start=normal),
        Segment("right_wall", (width, 0.0), u, (width, top), u, u),
    ]
    if dip_direction == "left":
        segs = [_mirror(s, width) for s in segs]
        names = {"left_wall": "right_wall", "right_wall": "left_wall"}
        segs = [Segment(names.get(s.name, s.name), s.a0, s.b0, s.a1, s.b1, s.w, s.skip_start, s.skip_end) for s in segs]
    return Boundaries(tuple(segs), rate=rate, friction_static=friction, friction_dynamic=friction, ramp_time=ramp_time)


def box_boundaries(width: float, height: float, friction: float = 0.3) -> Boundaries:
    """A fixed open box: left wall, base and right wall (no motion)."""
    zero = (0.0, 0.0)
    segs = (
        Segment("left_wall", (0.0, height), zero, (0.0, 0.0), zero),
        Segment("base", (0.0, 0.0), zero, (width, 0.0), zero),
        Segment("right_wall", (width, 0.0), zero, (width, height), zero),
    )
    return Boundaries(segs, rate=0.0, friction_static=friction, friction_dynamic=friction)
