"""The planar four-bar in closed form (Freudenstein), and seed 002's first-order error.

Loop (seed 002 eq. 1): ground pivot A at the origin, output pivot B at (l1, 0); driving link
l2 at angle phi2 from A to E; coupler l3 from E to P; output link l4 from B to P at angle
phi4_out (the seed's phi4 is phi4_out + pi). An ideal parallelogram (l1 = l3, l2 = l4)
transmits phi4_out = phi2.
"""

from __future__ import annotations

import numpy as np


def output_angle(phi2, l1, l2, l3, l4, near=None):
    """Exact output-link angle phi4_out [rad] for driving angle phi2 [rad].

    Freudenstein's equation K1 cos(t) - K2 cos(phi2) + K3 = cos(phi2 - t) for the output
    angle t, solved with the tangent half-angle substitution; of its two branches, the one
    closest to ``near`` (default: phi2, the parallelogram branch).
    """
    phi2 = np.asarray(phi2, float)
    near = phi2 if near is None else np.asarray(near, float)
    # output pivot B at (l1, 0): P = B + l4 e^{jt}, |P - E| = l3 with E = l2 e^{j phi2}
    # => A cos t + B sin t = C
    ex, ey = l2 * np.cos(phi2), l2 * np.sin(phi2)
    A = 2 * l4 * (l1 - ex)
    B = -2 * l4 * ey
    C = l3 ** 2 - l4 ** 2 - (l1 - ex) ** 2 - ey ** 2
    # (C + A) tan^2(t/2) - 2 B tan(t/2) + (C - A) = 0
    disc = A ** 2 + B ** 2 - C ** 2
    if np.any(disc < 0):
        raise ValueError("the four-bar cannot close at this driving angle")
    sq = np.sqrt(disc)
    t1 = 2 * np.arctan2(B + sq, C + A)
    t2 = 2 * np.arctan2(B - sq, C + A)

    def wrap(x):
        return (x + np.pi) % (2 * np.pi) - np.pi
    return np.where(np.abs(wrap(t1 - near)) <= np.abs(wrap(t2 - near)), near + wrap(t1 - near),
                    near + wrap(t2 - near))


def first_order_error(phi2, l2, dl1=0.0, dl2=0.0, dl3=0.0, dl4=0.0):
    """Seed 002 eq. 7: output angle error of a near-parallelogram [rad],
    (dl_s cos phi2 + dl_t) / (-l2 sin phi2) with dl_s = dl2 - dl4, dl_t = dl3 - dl1."""
    dls, dlt = dl2 - dl4, dl3 - dl1
    return (dls * np.cos(phi2) + dlt) / (-l2 * np.sin(phi2))
