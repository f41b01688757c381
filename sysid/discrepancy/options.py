"""The workflow's settings and its channel names (the replay's output order and the report's order)."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["ATTITUDE_CHANNELS", "CHANNELS", "CH_INDEX", "FORCING", "OUTPUT_CHANNELS", "Options"]


#: Output channels in the order of the replay outputs (x, y, z, roll, pitch, yaw).
OUTPUT_CHANNELS = ("x", "y", "heave", "roll", "pitch", "yaw")
#: Channels in report order.
CHANNELS = ("roll", "pitch", "yaw", "heave", "x", "y")
CH_INDEX = {c: i for i, c in enumerate(OUTPUT_CHANNELS)}
#: Extra-acceleration channels of the sparse regression (body frame), with units.
FORCING = (
    ("roll", "p_dot", "rad/s^2"), ("pitch", "q_dot", "rad/s^2"), ("yaw", "r_dot", "rad/s^2"),
    ("x", "a_xB", "m/s^2"), ("y", "a_yB", "m/s^2"), ("heave", "a_zB", "m/s^2"),
)


@dataclass(frozen=True)
class Options:
    """Settings of the workflow (defaults are the documented ones)."""

    horizon_s: float = 1.0
    long_horizon_s: float = 2.0      # second pass when nothing is significant on horizon_s (0: off)
    refit_horizon_s: float = 4.0     # a named effect's parameters are refitted on horizons this long (else on
                                     # long_horizon_s; 0: long_horizon_s only), workflow.refine_on_long_horizons
    pre_roll_frames: int = 25
    gn_iterations: int = 4
    min_height_m: float = 0.08
    max_tilt_rad: float = 1.05       # horizons with |roll| or |pitch| readings beyond 60 deg are left out
    block_horizons: int = 3          # train/test split: alternating blocks of this many horizons
    candidate_iterations: int = 5
    fit_min_decrease: float = 0.01  # a fit (candidate, initial states) stops when a step would lower its cost
                                    # (noise units, linearised) by less
    t_threshold: float = 4.0         # held-out paired t-statistic to call an improvement significant
    min_explained: float = 0.5       # fraction of the main channel's excess error a named effect must explain
    null_sigma: float = 3.0          # not named when every fitted parameter is within this many std of zero
    power_z: float = 1.645           # the excitation report's strengths are named with 95 % power: each bound
                                     # a one-sided 1.645 sigma of its statistic's noise above its threshold
    worse_z: float = 3.0             # not named when a channel's held-out z is below -worse_z ...
    worse_excess_ratio: float = 0.25  # ... and its excess RMS rises by more than this x its noise floor
    variant_gate_z: float = 2.0      # one-axis servo delays tried when the all-axes one improves a channel this much
    lookalike_z: float = 2.0         # two significant candidates within this many noise std of score are a pair
    bic_penalty: float = 1.0         # times p ln(N) / 2
    flag_excess_ratio: float = 0.25  # channel flagged when excess RMS > this x noise RMS ...
    flag_p_value: float = 1e-3       # ... and its residual fails the whiteness test at this level
    delay_frames: int = 3            # "delayed sticks" of the library
    stlsq_t: float = 6.0             # keep library terms with |t| above this
    max_library_horizons: int = 200
    max_fit_horizons: int = 60       # training horizons used by a candidate fit (evenly spaced subset)
    max_eval_horizons: int = 80      # held-out horizons used to score a candidate
    # attitude-only flights (no position in the log): docs/discrepancy.md, "Attitude-only logs"
    airborne_collective_fraction: float = 0.7  # airborne: armed, collective stick >= this x the model's hover stick ...
    liftoff_s: float = 1.0                     # ... for at least this long before the horizon's pre-roll
    pseudo_height_m: float = 5.0               # skid height of the position pseudo-reading (out of ground effect)
    pseudo_position_sigma_m: float = 10.0      # its weight: a weak prior on the unmeasured translation
    # mis-specified base model: docs/discrepancy.md, "A base model far from the data"
    misspec_threshold: float = 1.0             # attitude excess / noise floor that no library effect brings below this
    misspec_min_reduction: float = 0.5         # ... unless one at least halves that channel's gap (two missing effects)
    # screening (docs/discrepancy.md, "Screening"): a candidate is fitted in full only when its linearised prediction
    # could make it the named one
    screen: bool = True                        # False: every candidate of a pass is fitted
    screen_keep: int = 2                       # the best this many by predicted score are always fitted
    screen_fit_horizons: int = 30              # training horizons of the prediction's parameter step
    screen_factor: float = 3.0                 # contenders: predicted excess within this factor of the best ...
    screen_z_factor: float = 2.0               # ... and predicted z above the z to beat over this factor


ATTITUDE_CHANNELS = ("roll", "pitch", "yaw")
