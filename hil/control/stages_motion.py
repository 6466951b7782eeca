"""A gain schedule on the surface's motion: 15b's and 15a's gains while the surface moves along a force DOF.

    motion_gains  while the surface-velocity estimate says the surface moves along a force DOF
                  of {C} (Fig 8's table): 15b's Kfp capped, Kfi scaled       (hook schedule)
                  and 15a's D term scaled                                    (hook joint_torque)

Why.  While the surface moves at constant speed the joints slide (Coulomb friction: a constant
force, no damping), so the contact mode (the arm on the wrist and surface springs in series,
~40 Hz; ~60 Hz with 15b's P closing round it) is damped by the controller alone.  15b's P acts on
the force filter's output: at 60 Hz the 100 Hz Butterworth and the servo's ~1.5 samples put it
~85 deg behind, where a force feedback Kfp K x(t - tau) is a NEGATIVE damping of about
Kfp K sin(w tau) / w (Kfp 3 on the model's 4.2e5 N/m: ~ -3400 N s/m against the damping stage's
+3000).  While a joint is stuck (the hold, Fig 7, Fig 8 before and after the motion) friction
holds the arm and the loop is well damped; while it slides the net damping is about zero and the
hand bounces on the ~60 Hz mode (noise-free too; with a mass or friction off the model it loses
contact).  Lower Kfp while the surface moves leaves the damping stage the upper hand; the force
integral (15b's I) carries the tracking.  15a's D term acts on finite-difference joint rates that
chatter by an encoder quantum per sample while the joints slide (q1: 1e-5 rad, ~6 um at the
hand), tones that drive the wrist-hand mode (undamped in the plant): scaled down too, the
position DOFs hold still in Fig 8.  With nothing moving the gains are the law's (after any
earlier schedule: in the preset the stiffness stage's), so Fig 7, 9, 10 and the holds keep them.

Blend: w = clamp((|v_s| - speed_low) / (speed_high - speed_low), 0, 1), the largest over the
force DOFs (v_s: last cycle's surface-velocity estimate, ``c.v_s``, of the damping stage; None:
no estimate, w = 0); it rises at once and falls by dt / ``release_s`` per cycle.  Kfp becomes
Kfp + w (min(Kfp, kp_scale Kfp_law) - Kfp), Kfi x (1 - w (1 - ki_scale)), tau_p less
w (1 - kd_scale) Kpd qdot_e.  ``weight`` is public: damping_adaptive's ``motion_stage`` scales the
damping on it.  In the preset it comes after ``stiffness`` (which scales the main Kfp on a stiff
surface) and before ``hold`` (which blends its own hold gains in with nothing moving).  Plain
float arithmetic, no allocation per cycle.  Why and what it measured: docs/controller.md.
"""
from __future__ import annotations

from dataclasses import dataclass

from hybrid_hil.hil.control.params import check_pos
from hybrid_hil.hil.control.stages import Stage, StageParams


@dataclass(frozen=True)
class MotionGainsParams(StageParams):
    kp_scale: float = 0.5
    """While the surface moves 15b's Kfp is at most this x the law's own Kfp (1: unchanged; a
    schedule before this one that already lowered it further, the stiffness stage on a stiff
    surface, is kept)."""
    ki_scale: float = 1.0
    """15b's Kfi x this while the surface moves (1: unchanged)."""
    speed_low: float = 0.002
    """|v_s| along a force DOF, m/s, below which the gains are unchanged."""
    speed_high: float = 0.004
    """|v_s|, m/s, from which the scales are fully in (linear between)."""
    release_s: float = 0.05
    """Time for the blend to go back to the unscaled gains once the surface stops, s."""
    kd_scale: float = 1.0
    """15a's Kpd x this while the surface moves (1: unchanged): the D term acts on the
    finite-difference joint rates, which chatter by one encoder quantum per sample while the
    joints slide (q1: 1e-5 rad, ~6 um at the hand)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        check_pos(self, "kp_scale", "ki_scale", "kd_scale", "speed_low", zero_ok=True)
        check_pos(self, "speed_high", "release_s")
        for name in ("kp_scale", "ki_scale", "kd_scale"):
            if getattr(self, name) > 1.0:
                raise ValueError(f"{name}: must be <= 1 (the schedule only lowers gains), got {getattr(self, name)!r}")
        if self.speed_high <= self.speed_low:
            raise ValueError(f"speed_high: must be above speed_low ({self.speed_low!r}), got {self.speed_high!r}")


class MotionGains(Stage):
    """15b's Kfp / Kfi and 15a's D term scaled down while the surface moves along a force DOF.

    ``weight`` (0: still, 1: moving, the blend of the last cycle) is what it publishes."""

    Params = MotionGainsParams
    reads = ("v_s", "kfp", "kfi", "qde", "tau_p")

    def __init__(self, *a) -> None:
        super().__init__(*a)
        p = self.p
        self._lo = p.speed_low
        self._inv = 1.0 / (p.speed_high - p.speed_low)
        self._rel = self.dt / p.release_s
        self._dp = 1.0 - p.kp_scale
        self._di = 1.0 - p.ki_scale
        self._dd = 1.0 - p.kd_scale
        self._tp = [0.0] * self.n
        self._idx = ()
        self._kfp = [0.0] * self.n
        self._kfi = [0.0] * self.n
        self.weight = 0.0
        """Last cycle's blend (0: the gains as given, 1: fully scaled)."""

    def bind(self, law) -> None:
        super().bind(law)
        self._idx = tuple(j for j in range(self.n) if law.s[j])
        self._cap = [self.p.kp_scale * k for k in law.kfp]

    def reset(self, c) -> None:
        self.weight = 0.0

    def schedule(self, c) -> None:
        vs = c.v_s
        w = 0.0
        if vs is not None:
            for j in self._idx:
                v = vs[j]
                x = ((v if v >= 0.0 else -v) - self._lo) * self._inv
                w = x if x > w else w
            w = w if w < 1.0 else 1.0
        x = self.weight - self._rel
        w = x if x > w else w
        self.weight = w
        if w <= 0.0:
            self.weight = 0.0
            return
        n = self.n
        kfp, out, cap = c.kfp, self._kfp, self._cap
        for i in range(n):
            k = kfp[i]
            t = cap[i] if cap[i] < k else k        # min(the gain as given, kp_scale x the law's)
            out[i] = k + w * (t - k)
        c.kfp = out
        if self._di:
            si = 1.0 - w * self._di
            kfi, outi = c.kfi, self._kfi
            for i in range(n):
                outi[i] = kfi[i] * si
            c.kfi = outi

    def joint_torque(self, c) -> None:
        w = self.weight
        if w <= 0.0 or not self._dd:
            return
        # tau_p (15a) less w (1 - kd_scale) Kpd qdot_e: the D term scaled
        kpd, qde, tp, out = self.law.kpd, c.qde, c.tau_p, self._tp
        d = w * self._dd
        for i in range(self.n):
            out[i] = tp[i] - d * kpd[i] * qde[i]
        c.tau_p = out
