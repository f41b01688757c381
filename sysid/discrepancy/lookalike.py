"""Look-alikes (issue 26, item 3): two significant candidates whose scores are within the noise of the score.

The workflow names the best score. When another significant candidate scores within the noise of that score, the
choice is not the data's: the verdict must not pick one silently. :func:`choose` compares the two on the held-out
horizons both were scored on, by the statistic the workflow already uses (the held-out gain and its noise,
:func:`sysid.discrepancy.scoring.evaluate_candidate`), resolved over frequency bands (the evidence that separates
a lag from a second-order servo is where in frequency their responses part) and summed with each band weighted by
what it can show. A difference beyond noise names the winner and the record says why; otherwise the pair is
declared: the verdict says the two cannot be told apart on this flight and names both with their fits.

Every pair is a :class:`Lookalike` record (``Result.lookalikes``, JSON key ``lookalikes``), with what a flight
would need to separate the two: the frequencies where the two fitted servo paths differ most (for servo
candidates, :func:`servo_path`) and the factor by which the separating content would have to grow.
docs/discrepancy.md, "Look-alikes".
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sitl.params import Params
from sitl.servo import lagged_commands, omega_n_from_bandwidth
from sysid.discrepancy.candidates import SAME_MECHANISM
from sysid.discrepancy.data import FRAME_S
from sysid.discrepancy.localise import BANDS_HZ
from sysid.discrepancy.options import OUTPUT_CHANNELS, Options
from sysid.discrepancy.replay import Prepared, sampled_mask
from sysid.discrepancy.results import Evaluation, Record, describe
from sysid.discrepancy.statistics import heldout_noise_floor

__all__ = ["Lookalike", "SERVO_AXES", "choose", "clustered_std", "evidence_z", "near_significant", "pair_rule",
           "pair_statistics", "servo_path", "servo_separation", "summary", "with_fits"]

#: The servo path's axes: (name, command index, the servo_dynamics bandwidth that acts on it).
SERVO_AXES = (("roll", 0, "cyclic"), ("pitch", 1, "cyclic"), ("collective", 2, "collective"), ("tail", 3, "tail"))
#: The frequencies (Hz) the servo paths are compared on: up to the 25 Hz Nyquist frequency of the 50 Hz frames.
SERVO_F_HZ = np.linspace(0.1, 25.0, 250)


@dataclass
class Lookalike(Record):
    """Two significant candidates whose scores are within the noise of the score (``Result.lookalikes``).

    ``names``: [the best score's label, the other's]; ``fits``: per name ``{"parameters", "uncertainty",
    "description"}``; ``score_z``: the score difference over its noise std; ``evidence``: the held-out gain
    difference, ``evidence_z`` (what decides, :func:`evidence_z`; positive: the first name fits better), ``gain_z``
    (the whole spectrum), ``weighted_z`` (the bands weighted by what each can show)
    and its ``expected_z`` were one of the two right, and per band (``bands``: ``z``, ``difference``, the norm of the
    two models' output difference in noise units, ``noise``, ``expected_z``), the band that can show most
    (``band``, its ``z``); ``decided``: the evidence tells them apart (``winner`` the one named); ``separating``:
    what a flight needs to separate them (``band``, ``channel``: where the fitted models' outputs differ most
    against the noise; ``excitation_factor``: the factor by which the separating content must grow for the
    comparison to decide with 95 % power; ``servo``: the servo paths' gain and phase where they differ most, for
    servo candidates)."""

    names: list
    fits: list
    scores: list
    score_difference: float
    score_noise: float
    score_z: float
    evidence: dict
    decided: bool
    winner: str | None
    separating: dict
    text: str
    horizons: int = 0
    definition: str = ""
    fit_horizons_s: list = field(default_factory=list)
    significant: list = field(default_factory=list)   # per name: passed the naming tests (the second may be
                                                      # near_significant only)
    z: list = field(default_factory=list)             # per name: its held-out z


def clustered_std(d: np.ndarray) -> float:
    """The horizon-clustered standard deviation of ``sum(d)`` (``d`` per horizon): sqrt(G/(G-1) sum (d_j -
    mean)^2), as the parameters' sandwich and the excitation report's ``kappa`` take it."""
    d = np.asarray(d, float)
    g = d.size
    if g < 2:
        return 0.0
    return float(math.sqrt(g / (g - 1) * np.sum((d - d.mean()) ** 2)))


def pair_statistics(prep: Prepared, a: Evaluation, b: Evaluation) -> dict | None:
    """The held-out comparison of two fitted candidates on the horizons both replayed (None without them).

    Both residuals ``r_a``, ``r_b`` (measured - replayed, initial states refitted for each) in units of the noise
    floor. Per horizon the gain of ``a`` over ``b`` is ``d_j = |r_b|^2 - |r_a|^2``; with ``c = r_b - r_a`` (the
    two models' output difference) and ``a`` right (``r_a`` the white noise ``e``), ``d = 2 e'c + |c|^2``: its
    noise std is ``2 |c|``, as the workflow's held-out z takes it (``evaluate_candidate``), or the horizon-clustered
    std of the ``d_j`` when larger (a residual that varies from horizon to horizon beyond white noise). The score
    difference is half the gain difference less the BIC penalties, so its noise std is half that of ``sum d``.
    Per band of the localisation's :data:`~sysid.discrepancy.localise.BANDS_HZ` the same, on the horizons'
    Fourier coefficients (Parseval: the bands add up to the whole)."""
    ha, hb = a.residuals, b.residuals
    if ha is None or hb is None:
        return None
    ta, tb = np.round(np.asarray(ha.t0_s) / FRAME_S).astype(int), np.round(np.asarray(hb.t0_s) / FRAME_S).astype(int)
    common = np.intersect1d(ta, tb)
    if common.size < 3:
        return None
    ia = np.searchsorted(ta, common) if np.all(np.diff(ta) > 0) else np.array([list(ta).index(k) for k in common])
    ib = np.searchsorted(tb, common) if np.all(np.diff(tb) > 0) else np.array([list(tb).index(k) for k in common])
    kstart = np.round(prep.data.t_s[prep.K0] / FRAME_S).astype(int)
    idx = np.array([int(np.flatnonzero(kstart == k)[0]) for k in common])
    mask = sampled_mask(prep, idx)
    rb0 = np.asarray(ha.before)[ia]
    sig = heldout_noise_floor(prep, rb0, mask)
    act = np.isfinite(sig)

    def units(r):
        x = np.where(mask[:, :, None], np.asarray(r, float) / sig[None, None, :], 0.0)
        x[:, :, ~act] = 0.0
        return np.nan_to_num(x)

    xa, xb = units(np.asarray(ha.after)[ia]), units(np.asarray(hb.after)[ib])
    c = xb - xa
    d = np.sum(xb ** 2 - xa ** 2, axis=(1, 2))
    noise_gain = max(2.0 * float(np.sqrt(np.sum(c ** 2))), clustered_std(d))
    n = xa.shape[1]
    f = np.fft.rfftfreq(n, FRAME_S)
    w = np.full(f.size, 2.0)
    w[0] = 1.0
    if n % 2 == 0:
        w[-1] = 1.0
    Xa, Xb, C = (np.fft.rfft(x, axis=1) for x in (xa, xb, c))
    pa = w[None, :, None] * np.abs(Xa) ** 2 / n
    pb = w[None, :, None] * np.abs(Xb) ** 2 / n
    pc = w[None, :, None] * np.abs(C) ** 2 / n
    bands = {}
    for lo, hi in BANDS_HZ:
        sel = ((f > lo) & (f <= hi)) | ((lo == 0.0) & (f == 0.0))   # the localisation's (lo, hi]; the mean in the first
        if not sel.any():
            continue
        d_b = np.sum(pb[:, sel] - pa[:, sel], axis=(1, 2))
        c2 = float(np.sum(pc[:, sel]))
        noise_b = max(2.0 * math.sqrt(c2), clustered_std(d_b))
        per_ch = np.sum(pc[:, sel], axis=(0, 1))
        bands[f"{lo:g}-{hi:g} Hz"] = {
            "z": float(d_b.sum() / noise_b) if noise_b > 0 else 0.0, "difference": math.sqrt(c2),
            "gain_difference": float(d_b.sum()), "noise": noise_b,
            "expected_z": c2 / noise_b if noise_b > 0 else 0.0,
            "channel": OUTPUT_CHANNELS[int(np.argmax(per_ch))] if c2 > 0 else None}
    # the bands weighted by what each can show: with one of the two right, band b's gain difference has mean
    # +-|c_b|^2 and std s_b; the weights |c_b|^2 / s_b^2 give the most powerful sum (1/4 each for white noise,
    # where the weighted z is the whole spectrum's)
    wts = [(v["difference"] ** 2 / v["noise"] ** 2, v) for v in bands.values() if v["noise"] > 0]
    den = math.sqrt(sum((wt * v["noise"]) ** 2 for wt, v in wts))
    weighted_z = sum(wt * v["gain_difference"] for wt, v in wts) / den if den > 0 else 0.0
    return {"horizons": int(common.size), "gain_difference": float(d.sum()), "gain_noise": noise_gain,
            "gain_z": float(d.sum() / noise_gain) if noise_gain > 0 else 0.0,
            "weighted_z": float(weighted_z),
            "expected_z": float(math.sqrt(sum(v["expected_z"] ** 2 for v in bands.values()))),
            "difference": float(np.sqrt(np.sum(c ** 2))), "bands": bands}


def evidence_z(gain_z: float, weighted_z: float) -> float:
    """The held-out evidence of one candidate over the other: the whole-spectrum z (the workflow's own statistic)
    or the band-weighted one, whichever is larger, when they agree in sign; 0 when they do not. The weighted one
    is the more powerful where the noise is not white (a band whose gain varies from horizon to horizon weighs
    less); on white noise they are about equal. Two looks: under "the two fit alike" about 5-9 % of draws pass
    2 std, against 4.6 % for one."""
    return float(max(gain_z, weighted_z, key=abs)) if gain_z * weighted_z > 0 else 0.0


def pair_rule(score_a: float, score_b: float, score_noise: float, evidence_z: float, z_required: float) -> tuple:
    """The rule on two candidates, ``a`` the best score: ``(pair, decided, winner)``.

    ``score_noise``: the std of the score difference; ``evidence_z``: the held-out gain difference (``a`` over
    ``b``: the score difference without the BIC penalties), the frequency bands weighted by what each can show,
    over its std (:func:`evidence_z`). ``a`` leads beyond noise, no pair, when both its score
    lead and its evidence are at least ``z_required`` std: the score alone is not enough, since the penalties differ
    by a constant that says nothing of the data (a one-parameter lag ahead of a three-parameter servo by its penalty
    alone is the issue's look-alike). A pair is decided by the evidence, ``|evidence_z| >= z_required``:
    ``winner`` "a" or "b" by its sign; else it is declared (``winner`` None)."""
    score_z = (score_a - score_b) / score_noise if score_noise > 0 else math.copysign(math.inf, score_a - score_b)
    if score_z >= z_required and evidence_z >= z_required:
        return False, False, "a"
    if abs(evidence_z) >= z_required:
        return True, True, "a" if evidence_z > 0 else "b"
    return True, False, None


def servo_path(params: Params, f_hz=SERVO_F_HZ) -> dict:
    """The servo path of ``params`` per axis (:data:`SERVO_AXES`): the complex frequency response from the
    command to the swashplate at ``f_hz``: the servo_delay first-order lag 1 / (1 + i w tau) on its axes and the
    servo_dynamics second-order servo w_n^2 / (w_n^2 - w^2 + 2 i zeta w_n w) (below its rate limits,
    :mod:`sitl.servo`), each when on."""
    w = 2.0 * math.pi * np.asarray(f_hz, float)
    out = {ax: np.ones(w.size, complex) for ax, _, _ in SERVO_AXES}
    if params.effect_enabled("servo_delay"):
        lag = lagged_commands(params["effects.servo_delay.axes"])
        tau = params["effects.servo_delay.tau_s"]
        for ax, i, _ in SERVO_AXES:
            if i in lag:
                out[ax] = out[ax] / (1.0 + 1j * w * tau)
    if params.effect_enabled("servo_dynamics"):
        zeta = params["effects.servo_dynamics.damping_ratio"]
        for ax, _, bw in SERVO_AXES:
            wn = omega_n_from_bandwidth(params[f"effects.servo_dynamics.{bw}_bandwidth_hz"], zeta)
            out[ax] = out[ax] * wn ** 2 / (wn ** 2 - w ** 2 + 2j * zeta * wn * w)
    return out


def servo_separation(pa: Params, pb: Params, f_hz=SERVO_F_HZ) -> dict | None:
    """Where the servo paths of two models differ most: the axis and frequency of the largest |H_a - H_b|, the
    gains and phases (deg) of both there, and the band where the difference is at least half of it (the stick
    content a separating flight needs). None when the paths agree to 1e-3 everywhere (no servo candidate)."""
    f = np.asarray(f_hz, float)
    ha, hb = servo_path(pa, f), servo_path(pb, f)
    best = None
    for ax, _, _ in SERVO_AXES:
        dh = np.abs(ha[ax] - hb[ax])
        k = int(np.argmax(dh))
        if best is None or dh[k] > best[1]:
            best = (ax, float(dh[k]), k, dh)
    ax, dmax, k, dh = best
    if dmax < 1e-3:
        return None
    half = np.flatnonzero(dh >= 0.5 * dmax)
    return {"axis": ax, "f_hz": float(f[k]), "difference": dmax,
            "gain": [float(abs(ha[ax][k])), float(abs(hb[ax][k]))],
            "phase_deg": [float(np.degrees(np.angle(ha[ax][k]))), float(np.degrees(np.angle(hb[ax][k])))],
            "band_hz": [float(f[half[0]]), float(f[half[-1]])]}


def _fit_of(ev: Evaluation) -> dict:
    c = ev.candidate
    return {"parameters": {k: float(v) for k, v in zip(c.parameters, ev.theta, strict=False)},
            "uncertainty": {k: float(s) for k, s in zip(c.parameters, ev.std, strict=False)},
            "description": describe(ev)}


def _text(rec: Lookalike) -> str:
    a, b = rec.names
    if not rec.decided:
        below = ("" if not rec.significant or rec.significant[1]
                 else f"; z {rec.z[1]:.2f}, below the z to beat")
        return (f"{a} and {b} cannot be told apart on this flight: either {rec.fits[0]['description']} (score "
                f"{rec.scores[0]:.4g}) or {rec.fits[1]['description']} (score {rec.scores[1]:.4g}{below})")
    ev = rec.evidence
    loser = b if rec.winner == a else a
    return (f"{rec.winner} told from {loser}: scores {rec.scores[0]:.4g} and {rec.scores[1]:.4g} "
            f"({rec.score_z:.2f} noise std apart, the penalties included), and its held-out residual is smaller "
            f"beyond noise (z "
            f"{abs(ev['gain_z']):.1f} over the whole spectrum, {abs(ev['weighted_z']):.1f} with the bands weighted "
            f"by what each can show; {ev['band']} shows most)")


def _record(prep: Prepared, a: Evaluation, b: Evaluation, opt: Options) -> Lookalike | None:
    """The pair record of ``a`` (the best score) and ``b``, or None when ``a`` leads beyond noise or they cannot be
    compared."""
    st = pair_statistics(prep, a, b)
    if st is None or not st["bands"]:
        return None
    noise = 0.5 * st["gain_noise"]
    band = max(st["bands"], key=lambda k: st["bands"][k]["expected_z"])
    bz = st["bands"][band]["z"]
    ev_z = evidence_z(st["gain_z"], st["weighted_z"])
    pair, decided, who = pair_rule(a.score, b.score, noise, ev_z, opt.lookalike_z)
    if not pair:
        return None
    if decided and who == "b" and not b.significant:   # better, but below the z to beat: it cannot be named
        decided, who = False, None
    la, lb = a.candidate.label, b.candidate.label
    diff = st["bands"][band]["difference"]
    # the weighted z expected with one of the two right grows with the separating content (its white part
    # linearly): the factor that content needs for the comparison to decide with 95 % power
    factor = (opt.lookalike_z + opt.power_z) / st["expected_z"] if st["expected_z"] > 0 else math.inf
    sep = {"band": band, "channel": st["bands"][band]["channel"], "difference": diff,
           "excitation_factor": float(factor),
           "servo": servo_separation(a.params, b.params) if a.params is not None and b.params is not None else None}
    rec = Lookalike(names=[la, lb], fits=[_fit_of(a), _fit_of(b)], scores=[float(a.score), float(b.score)],
                    score_difference=float(a.score - b.score), score_noise=float(noise),
                    score_z=float((a.score - b.score) / noise) if noise > 0 else 0.0,
                    evidence={"statistic": "held-out gain difference (noise units) over its noise std, the bands "
                                           "weighted by |c_b|^2 / s_b^2",
                              "evidence_z": ev_z, "weighted_z": st["weighted_z"], "expected_z": st["expected_z"],
                              "gain_z": st["gain_z"],
                              "bands": st["bands"], "band": band, "z": bz},
                    decided=decided, winner=(la if who == "a" else lb) if decided else None, separating=sep,
                    text="", horizons=st["horizons"],
                    definition=f"a pair: score or held-out evidence lead below {opt.lookalike_z:g} of its noise std; "
                               f"decided: the evidence (held-out gain difference, bands weighted by what each shows) "
                               f"beyond {opt.lookalike_z:g} of its noise std",
                    fit_horizons_s=[a.fit_horizon_s or a.horizon_s, b.fit_horizon_s or b.horizon_s],
                    significant=[bool(a.significant), bool(b.significant)],
                    z=[float(a.t), float(b.t)])
    rec.text = _text(rec)
    return rec


def _related(a: Evaluation, b: Evaluation) -> bool:
    """One mechanism at two fidelities (:data:`SAME_MECHANISM`): naming either names the effect, no pair."""
    return a.candidate.name == b.candidate.name and a.candidate.name in SAME_MECHANISM


def near_significant(ev: Evaluation, opt: Options) -> bool:
    """Fitted in full and failing the naming on its held-out z alone, by less than ``opt.lookalike_z`` (score
    positive, not at its null, no channel made worse, half of its main channel's excess explained): a look-alike
    of a named effect even though it could not be named itself (servo_delay hidden at 24 ms, seed 6201: the lag
    scored 28.8 at z 3.47, the servo dynamics 23.0 at z 4.15 and was named)."""
    t_need = ev.t_required if ev.t_required is not None else opt.t_threshold
    return bool(not ev.significant and not ev.screened and ev.error is None and ev.residuals is not None
                and ev.t is not None and ev.t >= t_need - opt.lookalike_z and ev.score > 0 and not ev.parameters_null
                and not ev.worse_channels and ev.explained is not None and ev.explained >= opt.min_explained)


def choose(prep: Prepared, sig: list, opt: Options, evaluations=()) -> tuple:
    """The significant candidate to name and the look-alike records of it (``(best, [Lookalike])``).

    The best score, unless a significant candidate within the noise of its score fits the held-out data better
    beyond noise (:func:`pair_rule`): then that one (and its own pairs are taken against the others). The pass's
    other ``evaluations`` that are :func:`near_significant` are look-alikes too; one of them that fits better
    cannot be named, and the pair is declared."""
    ids = {id(e) for e in sig}
    contenders = list(sig) + [e for e in evaluations if id(e) not in ids and near_significant(e, opt)]
    best = max(sig, key=lambda e: e.score)
    seen = {id(best)}
    while True:
        recs = [r for e in sorted(contenders, key=lambda e: -e.score) if e is not best and not _related(best, e)
                for r in [_record(prep, best, e, opt)] if r is not None]
        beaten = [e for r in recs if r.decided and r.winner != best.candidate.label
                  for e in sig if e.candidate.label == r.winner and id(e) not in seen]
        if not beaten:
            return best, recs
        best = max(beaten, key=lambda e: e.score)
        seen.add(id(best))


def with_fits(rec: Lookalike, a: Evaluation, b: Evaluation | None = None) -> Lookalike:
    """The record with the named candidate's final fit (after the long-horizon refit) and, when given, the other's
    refit; the text renewed."""
    for ev in (a, b):
        if ev is not None and ev.candidate.label in rec.names:
            i = rec.names.index(ev.candidate.label)
            rec.fits[i] = _fit_of(ev)
            rec.fit_horizons_s[i] = ev.fit_horizon_s or ev.horizon_s
    rec.text = _text(rec)
    return rec


def summary(rec: Lookalike) -> list[str]:
    """The record in plain words (``table.txt``): the verdict's sentence and what would separate the two."""
    out = [rec.text]
    sep = rec.separating
    sv = sep.get("servo")
    if sv:
        a, b = rec.names
        out.append(f"the fitted servo paths differ most on the {sv['axis']} servo at {sv['f_hz']:.2g} Hz (gain "
                   f"{sv['gain'][0]:.2f} for {a}, {sv['gain'][1]:.2f} for {b}; phase {sv['phase_deg'][0]:.0f} and "
                   f"{sv['phase_deg'][1]:.0f} deg), by half of that or more over {sv['band_hz'][0]:.2g}-"
                   f"{sv['band_hz'][1]:.2g} Hz: a flight with stick content there separates them")
    out.append(f"the two fitted models' outputs differ most against the noise on the {sep['band']} band "
               f"({sep['channel']}; {sep['difference']:.2g} noise std over {rec.horizons} held-out horizons)"
               + ("" if rec.decided else f"; the content that separates them would have to grow "
                                         f"{sep['excitation_factor']:.2g}x for the comparison to decide"))
    return out
