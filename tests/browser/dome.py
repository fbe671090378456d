"""The small paraboloid dome the browser test and tools/schemathesis.sh submit, as OBJ text.

The same surface as the Rust harness's `e2e::dome_obj` (`solver::corpus::paraboloid_dome`), for
scripts that cannot call Rust. Run as a script, it prints the OBJ on stdout.
"""

import math


def dome_obj(radius=50.0, height=15.0, rings=8):
    """A paraboloid dome over a disk, triangulated in hexagonal rings (6k vertices in ring k)."""
    return ring_obj(rings, lambda t: (radius * t, height * (1 - t * t)))


def cap_obj(radius=50.0, angle_deg=90.0, rings=8):
    """A sphere cap of `angle_deg` from the pole to its rim (90: a hemisphere), in the same
    rings, evenly spaced in angle."""
    def profile(t):
        angle = math.radians(angle_deg) * t
        return radius * math.sin(angle), radius * math.cos(angle)
    return ring_obj(rings, profile)


def ring_obj(rings, profile):
    """A surface of revolution over hexagonal rings: `profile(t)` gives the radius and height
    of ring t = k / rings, from the pole (t = 0) to the rim (t = 1)."""
    points = [(0.0, 0.0, profile(0.0)[1])]
    for k in range(1, rings + 1):
        r, z = profile(k / rings)
        points += [(r * math.cos(2 * math.pi * i / (6 * k)), r * math.sin(2 * math.pi * i / (6 * k)), z)
                   for i in range(6 * k)]
    start = lambda k: 0 if k == 0 else 1 + 3 * k * (k - 1)  # first vertex of ring k
    faces = []
    for k in range(1, rings + 1):
        n_outer, n_inner = 6 * k, max(6 * (k - 1), 1)
        for i in range(n_outer):
            # Each outer edge makes a triangle with the nearest inner vertex; the gaps between
            # them are closed by triangles on the inner ring.
            a, b = start(k) + i, start(k) + (i + 1) % n_outer
            j = round(i * n_inner / n_outer) % n_inner
            j_next = round((i + 1) * n_inner / n_outer) % n_inner
            inner = start(k - 1) + j
            faces.append((inner, a, b))
            if k > 1 and j_next != j:
                faces.append((inner, b, start(k - 1) + j_next))
    lines = [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in points]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    print(dome_obj(), end="")
