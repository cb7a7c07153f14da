"""Fatigue damage of the asphalt from a strain history (issue 15, item 4;
docs/MODEL.md section 11.4): cycles by rainflow counting, each cycle's
tensile strain into a transfer function, Miner's sum.

- **Rainflow**: ASTM E1049-85 (reapproved 2017), section 5.4.4, the
  three-point rule on the history's reversals: with X the latest range and
  Y the one before it, X >= Y closes Y, as a half cycle if Y holds the
  history's first point (that point is dropped) or else as a full cycle
  (both of Y's points are dropped); at the end every range left is a half
  cycle.
- **Tensile strain of a cycle**: asphalt cracks in tension, so a cycle from
  eps_lo to eps_hi counts with its tensile part, max(eps_hi, 0) -
  max(eps_lo, 0): the whole range for a cycle in tension, its peak for one
  that crosses zero, nothing for one in compression.
- **Transfer function**: the Asphalt Institute's (MS-1, 1982; Huang,
  Pavement Analysis and Design, eq. 7.6), cycles to fatigue cracking of
  20 % of the wheel path, N_f = k1 eps_t^-k2 E^-k3 with k1 = 0.0796,
  k2 = 3.291, k3 = 0.854, eps_t in m/m and E the asphalt modulus in psi;
  the constants are parameters (fatigue_k1..3, fatigue_modulus).
- **Miner**: the damage of a history is sum count_i / N_f(eps_t,i).
"""
import numpy as np

#: Pa per psi
PSI = 6894.757293168


def reversals(series):
    """The turning points of a sequence: its first and last points and every
    point where the direction changes (flat runs count once)."""
    s = np.asarray(series, dtype=float)
    if s.size < 2:
        return s.copy()
    keep = np.r_[True, np.diff(s) != 0.0]
    s = s[keep]
    if s.size < 3:
        return s
    d = np.diff(s)
    turn = np.r_[True, d[1:] * d[:-1] < 0.0, True]
    return s[turn]


def rainflow(series):
    """Rainflow cycles of a history: array of (low, high, count), shape (k, 3),
    count 1.0 for a full cycle and 0.5 for a half (ASTM E1049 5.4.4)."""
    cycles, stack = [], []
    for point in reversals(series):
        stack.append(point)
        while len(stack) >= 3:
            x = abs(stack[-1] - stack[-2])
            y = abs(stack[-2] - stack[-3])
            if x < y:
                break
            a, b = stack[-3], stack[-2]
            if len(stack) == 3:
                cycles.append((min(a, b), max(a, b), 0.5))
                del stack[0]
            else:
                cycles.append((min(a, b), max(a, b), 1.0))
                del stack[-3:-1]
    for a, b in zip(stack[:-1], stack[1:]):
        cycles.append((min(a, b), max(a, b), 0.5))
    return np.array(cycles, dtype=float).reshape(-1, 3)


def tensile_strain(low, high):
    """The tensile part of a cycle from ``low`` to ``high`` (m/m)."""
    return np.maximum(high, 0.0) - np.maximum(low, 0.0)


def cycles_to_failure(strain, k1=0.0796, k2=3.291, k3=0.854, modulus=2400e6):
    """N_f = k1 strain^-k2 (modulus / psi)^-k3: load cycles to fatigue
    cracking at tensile strain ``strain`` (m/m) for an asphalt modulus
    ``modulus`` (Pa); the Asphalt Institute's constants by default. Infinite
    for strain <= 0."""
    strain = np.asarray(strain, dtype=float)
    with np.errstate(divide="ignore"):
        life = k1 * np.where(strain > 0, strain, np.nan) ** -k2 * (modulus / PSI) ** -k3
    return np.where(strain > 0, life, np.inf)


def miner_damage(series, **transfer):
    """Miner's damage sum_i count_i / N_f of a strain history (m/m), cycles by
    :func:`rainflow`, each with its tensile part; ``transfer`` the keywords of
    :func:`cycles_to_failure`."""
    cycles = rainflow(series)
    if cycles.size == 0:
        return 0.0
    life = cycles_to_failure(tensile_strain(cycles[:, 0], cycles[:, 1]), **transfer)
    return float(np.sum(cycles[:, 2] / life))


def transfer_constants(params):
    """The keywords of :func:`cycles_to_failure` from PavementParams
    (fatigue_modulus 0: E1)."""
    return dict(k1=params.fatigue_k1, k2=params.fatigue_k2, k3=params.fatigue_k3,
                modulus=params.fatigue_modulus if params.fatigue_modulus > 0 else params.E1)


def damage_along_line(history, params):
    """Damage per pass at each output point of a line: ``history`` (m/m),
    shape (2, samples, points) (eps_x, eps_y, as StrainGauge.history), each
    point's damage the larger of its two components' Miner sums. Returns
    (damage (points,), largest tensile strain (m/m) over the history)."""
    transfer = transfer_constants(params)
    damage = np.array([max(miner_damage(history[0, :, p], **transfer),
                           miner_damage(history[1, :, p], **transfer))
                       for p in range(history.shape[2])])
    peak = float(history.max()) if history.size else 0.0
    return damage, peak
