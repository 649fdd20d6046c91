# Controller configuration: objective, constraints, compensation and solver.
# Schema: boiler_ctrl/core/config.py. Group and signal names refer to config/signals.yaml.
schema: boiler_ctrl.controller/1

# Error compensation: mean of the last S prediction errors (the paper: S = 50 for all). "model": each
# target's S as training chose it on its validation rows from 0 (off), 1, 2, 5, 10, 20, 50 (a target whose
# compensated error was shown worse, beyond two standard errors, runs uncompensated); a number: that S
# for every target.
compensation_window: model

# Objective, minimised each tick over the controllables u for the next tick. Every term is
# normalised by a scale in engineering units, so a weight of 1 means "one scale unit costs 1":
#   balance: weight * variance(group's predicted values) / scale^2
#            (for two O2 sides the variance is (difference / 2)^2)
#   level:   weight * mean(group's predicted values) / scale, negated for "maximize"
#   move_suppression: weight * sum(((u - u_now) / max_move_per_tick)^2)
objective:
  balance:
    - {group: zone_temperatures, weight: 1.0, scale_per_unit: 10.0}   # degC
    - {group: flue_o2, weight: 1.0, scale_per_unit: 0.1}              # pct
  level:
    # heat is bought with NOx (a hotter furnace makes more of it): at these weights 10 degC more
    # costs about 0.5 and the NOx it makes (about +7 %, 22 mg/Nm3 on the twin) about 2.2, so the
    # identified controller keeps mean NOx at or below base control's (on 14 of 15 runs of bench
    # control --history-seeds; a weight of 1.5 on all 15, at a cost in balance: README) and takes
    # its gains from balance and lower O2
    - {group: zone_temperatures, direction: maximize, weight: 0.5, scale_per_unit: 10.0}
    - {group: flue_o2, direction: minimize, weight: 1.0, scale_per_unit: 0.1}
    - {group: flue_nox, direction: minimize, weight: 1.0, scale_per_unit: 10.0}    # mg/Nm3
  move_suppression: 0.02

constraints:
  # Sums over controllable groups. equals_signal: the sum must equal that signal's current value
  # (the master's demand); if move limits cannot reach it in one tick, the sum is brought as close
  # as they allow and the reason is recorded. band_fraction_of_current: within +/- that fraction
  # of the group's current sum.
  sums:
    - {group: coal_feeders, equals_signal: coal_demand_tph}
    - {group: air_throttles, band_fraction_of_current: 0.10}
  # Limits on predicted targets (a group applies to each member), soft (a penalised slack).
  # Each is held with a margin so that the true value keeps to it (boiler_ctrl/core/margins.py):
  # margin_quantile q: the q-quantile of how far the compensated prediction recently fell short
  # on the dangerous side (over margin_window ticks, default 50), so a bias where the controller
  # now operates raises the floor within a few ticks; margin_sigma: the cold start, that many
  # validation RMSEs (alone, without a quantile: that many spreads of the compensated errors).
  # analyser_accuracy (in the target's unit, default 0) joins either: those errors are
  # measured against the analyser and cannot see its own error, which the true value carries.
  # Give the analyser's stated accuracy; 0.1 % O2 here (the twin's O2 analysers err by about
  # 0.1 % O2, coloured and white together). analyser_combination: sum (added, the default) or
  # quadrature (the root of the sum of squares, for independent errors). Added here: in
  # quadrature the twin's true O2 went below its floor on up to 3.9 % of ticks, the second
  # plant's (drifting probes) on up to 7.3 %, and no real plant can measure that (README).
  # mean_over_ticks N: a ceiling on the rolling mean over N ticks, as a permit is written
  # (8 ticks of 432 s: about an hour); the next value is held to what keeps that mean within it.
  outputs:
    - {group: flue_o2, min: 2.0, margin_sigma: 2.0, margin_quantile: 0.95, analyser_accuracy: 0.1}
    - {group: zone_temperatures, max: 1450.0, margin_sigma: 2.0, margin_quantile: 0.95}
    - {group: flue_nox, max: 450.0, mean_over_ticks: 200, margin_sigma: 2.0, margin_quantile: 0.95}
  # Per-controllable move-limit overrides (commissioning); default: the catalog's max_move_per_tick.
  move_limits: {}

# Bad input (boiler_ctrl/core/validation.py). A critical signal bad for more than max_bad_reads
# consecutive frames sheds the controller to HOLD (no commands; the DCS keeps its base control);
# it resumes after resume_after_good_ticks good frames, from the plant's current values.
# Default critical set: targets, controllables, and the signals sums follow. Non-critical bad
# signals are held at their last good value (hold) or drop the tick (drop).
inputs:
  max_bad_reads: 2
  resume_after_good_ticks: 3
  stuck_ticks: 20
  max_age_s: 1296          # three ticks
  noncritical_bad: hold

# The plant following the commands (boiler_ctrl/core/health.py, and the audit's plant side): a
# read-back further than tolerance_moves move limits from the command the plant should hold, after
# the fuel master's common factor is taken out of a group whose sum it sets, on `scans` scans in a
# row, puts the controller in HOLD (it stays there until an operator requests ON or IDENTIFY again).
plant_follow:
  scans: 2
  tolerance_moves: 0.05

# OSQP. Each tick is one ADMM pass at eps_abs/eps_rel, then polishing (an exact solve on the
# active set ADMM found). The polished point is certified: feasible, stationary, and with a
# complementarity (duality) gap below optimality_tol (objective units), which bounds how far it is
# from the optimum. Only an uncertified tick is refined: ADMM goes on from where it stopped to
# refine_eps. OSQP's own duality-gap test (check_dualgap) is off because the certificate does that
# job exactly, and it doubled the iterations. Every result is re-checked to 1e-9 against bounds,
# move limits and sums before it is used. The wall-clock limit is a share of the tick, so a busy
# machine does not turn a slow solve into a hold; the audit's replay has no limit at all.
solver:
  max_iter: 4000
  time_limit_fraction_of_tick: 0.01   # wall clock, over at most three passes (432 s tick: 1.44 s each)
  eps_abs: 1.0e-5
  eps_rel: 1.0e-5
  refine_eps: 1.0e-6
  optimality_tol: 1.0e-6
  check_dualgap: false
  rho: 0.1
  check_termination: 5

# Mode IDENTIFY (an operator selects it with controller/set_mode, SetpointCommand.MODE_IDENTIFY):
# as ON, with a generalised-binary-noise test move superimposed on each solution, in the manner of
# closed-loop step testing. Each channel's amplitude is amplitude_moves of its move limit and flips
# with switch_probability per tick (mean hold 1/p ticks); the solution may range reach_moves move
# limits beyond the model's validity region meanwhile. Test moves keep to bounds, move limits and
# sums, are dropped where they would push a predicted output past its limit, and are recorded
# (Solution.test_move) so the audit re-derives them. Train on history plus such recordings, and
# the validity region covers where the tests went. A full move limit, not half: the gains are
# learned from these moves against the plant's own noise, and at 0.5 the identified controller
# was worse than the one before it on some histories (bench control --history-seeds, README).
# A flip every 3 ticks or so, not every 10: the QP uses the model's gain of the next tick's
# controllables, which the fit can tell apart from the lagged ones only on ticks where a channel
# moved; at 0.1 the worst O2 side difference over five histories was 0.73 of the yardstick, at 0.3
# 0.88, at 0.5 (white) 0.81 on the two worst histories (README).
# A group whose sum the master sets (the feeders) takes its mean out, so one feeder's move reaches
# up to 2 (1 - 1/n) amplitudes; the solution plus the move is then held to the move limits, and
# the recorded test move is the designed one (the audit draws the same sequence from the seed).
identification:
  amplitude_moves: 1.0
  switch_probability: 0.3
  reach_moves: 5.0
  seed: 1
