"""The one independent reference for hilumi's Energy Score, used by every Python test.

It shares no code with hilumi's C++: rotation matrices from quaternions (normalised
first, as hilumi documents), the double sum over ordered pairs n != m exactly as
SPEC.md writes it, numpy throughout.

The geodesic is the angle of R = R1^T R2, computed as
    atan2(|(R32 - R23, R13 - R31, R21 - R12)| / 2, (tr(R) - 1) / 2)
which equals the paper's arccos((tr(R1^T R2) - 1) / 2) on SO(3) (the two
arguments are sin and cos of the angle) but keeps full precision near 0 and pi,
where arccos of a number near +-1 loses half the digits. With it the reference
agrees with hilumi to about 1e-15, so tests can hold hilumi to 1e-12 instead of
to the ~1e-8 an arccos reference would need for identical chunks.
"""
import numpy as np

PAPER_WEIGHTS = (0.5, 0.25, 0.25)


def rotation(q):
    """Rotation matrix of the quaternion q = (w, x, y, z), normalised first."""
    w, x, y, z = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def geodesic(q1, q2):
    r = rotation(q1).T @ rotation(q2)
    sin = np.linalg.norm([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]]) / 2.0
    cos = (np.trace(r) - 1.0) / 2.0
    return float(np.arctan2(sin, cos))


def rho(a, b, w=PAPER_WEIGHTS):
    """Chunk distance rho(A, B) of two (T, 8) arrays [px,py,pz,qw,qx,qy,qz,g]."""
    total = 0.0
    for u, v in zip(a, b):
        dp = np.sum((u[:3] - v[:3]) ** 2)
        dr = geodesic(u[3:7], v[3:7])
        total += w[0] * dp + w[1] * dr * dr + w[2] * (u[7] - v[7]) ** 2
    return float(np.sqrt(total / len(a)))


def energy_score(samples, human, w=PAPER_WEIGHTS):
    """ES(H) = 1/N sum_n rho(A_n, H) - 1/(2N(N-1)) sum_{n != m} rho(A_n, A_m)."""
    n = len(samples)
    fit = sum(rho(s, human, w) for s in samples) / n
    spread = sum(rho(samples[i], samples[j], w) for i in range(n) for j in range(n) if i != j)
    return fit - spread / (2 * n * (n - 1))
