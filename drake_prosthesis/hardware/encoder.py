"""Motor-side incremental encoders seen at the joint (paper §V, AMPRO3).

Each AMPRO3 joint is driven through a timing belt and a harmonic gearbox
(reduction 120 at the knee, 175 at the ankle); its ELMO motion controller
reads an incremental encoder on the motor. One count of c counts per motor
revolution is therefore

    Δθ = 2π / (c · r)

at the joint: with c = 8192, 6.4e-6 rad at the knee and 4.4e-6 rad at the
ankle. The encoder is zeroed with the joint at θ = 0 and counts to the
nearest edge, so the reading n = round(θ / Δθ) is within Δθ / 2 of the
joint angle.
"""

from __future__ import annotations

import numpy as np


def joint_resolution(counts_per_rev: int, reduction: float) -> float:
    """Δθ = 2π / (c · r): one encoder count, in rad at the joint."""
    if counts_per_rev <= 0 or reduction <= 0:
        raise ValueError(f"counts_per_rev ({counts_per_rev}) and reduction ({reduction}) "
                         "must be positive")
    return 2.0 * np.pi / (counts_per_rev * reduction)


def encoder_counts(joint_angle, counts_per_rev: int, reduction) -> np.ndarray:
    """n = round(θ / Δθ): the encoder reading (counts) of joint angles θ (rad).

    ``reduction`` may be one number or one per joint (an array like θ).
    """
    resolution = _resolutions(counts_per_rev, reduction)
    return np.rint(np.asarray(joint_angle, float) / resolution).astype(np.int64)


def joint_angle(counts, counts_per_rev: int, reduction) -> np.ndarray:
    """θ = n Δθ: the joint angle (rad) an encoder reading stands for."""
    return np.asarray(counts, float) * _resolutions(counts_per_rev, reduction)


def quantize(angle, counts_per_rev: int, reduction) -> np.ndarray:
    """The joint angle as the encoder reports it: within Δθ / 2 of ``angle``."""
    return joint_angle(encoder_counts(angle, counts_per_rev, reduction), counts_per_rev,
                       reduction)


def _resolutions(counts_per_rev: int, reduction) -> np.ndarray | float:
    r = np.asarray(reduction, float)
    if r.ndim == 0:
        return joint_resolution(counts_per_rev, float(r))
    return np.array([joint_resolution(counts_per_rev, float(x)) for x in r])
