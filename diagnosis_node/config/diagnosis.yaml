# rubmon diagnosis thresholds and weights: the one file (every key is also a ROS parameter of
# diagnosis_node, dotted, e.g. `debounce.raise_frames`).  How each value was chosen is in the
# comment beside it and in README.md "Diagnosis".  Units are SI unless a key says otherwise.

# Orders the indicators read from each spectrum (fvs_node publishes these by default).
orders: [0.3333333333333333, 0.5, 0.6666666666666666, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0]

# Debounce: a level is raised after `raise_frames` consecutive frames at or above it, and
# lowered after `clear_frames` consecutive frames below it, to the highest level of those
# frames (hysteresis).  An input gap (STALE) resets it.
debounce:
  raise_frames: 3          # 0.6 s at the rig's 5 frames/s: longer than one impact burst
  clear_frames: 5          # 1 s: an alarm does not flicker off between intermittent touches

# Indicators are averaged over this many consecutive frames of one channel before the rules
# read them (power average for amplitudes): a frame of 1024 samples carries ~10 revolutions,
# and the harmonic indicators of one frame scatter with the sensor noise.
smoothing_frames: 3

# Speed-dependent rules use Omega = omega / omega_n.  omega_n comes from rig/config
# (first_critical_speed_rad_s); this value is used only when rig/config has none (0: unknown).
first_critical_speed_rad_s: 0.0

# Fractional components (1/3X, 0.5X, 2/3X) are not judged when the speed changed by more than
# this fraction since the previous frame: the FVS takes one speed per frame, and a fast sweep
# smears 1X and its harmonics into the orders between them (a healthy 300 rpm/s coast-down,
# 4 % per frame at 1500 rpm, showed 0.5X at 4-5 % of 1X).  2 %: 100 rpm/s above 1000 rpm.
max_speed_change: 0.02

# Frames below this speed are not judged (slow roll, start-up): rad/s.
min_speed_rad_s: 20.0

# A channel is judged only when its 1X stands this far above the noise floor of one FVS order
# (Ra(1X) / (0.09 x noise r.m.s.)): below it every harmonic ratio is mostly sensor noise.  At 20
# the ratios scatter by ~0.05.  (The model's housing velocity at 600 rpm is ~0.001 mm/s, under a
# 0.002 mm/s velocity-sensor noise.)
min_snr: 20.0

# Severity levels from the contact duty (fraction of time in contact), the physical meaning of
# mild / moderate / severe used both by the orbit rule and by the accuracy suite's labels:
# mild: local, intermittent touches; moderate: contact on a sizeable part of every revolution;
# severe: contact most of the time (approaching full annular rub).
contact_duty:
  mild: 0.0                # any contact at all
  moderate: 0.15
  severe: 0.40
  min_fraction: 0.005      # fewer samples than this in contact do not count
  noise_margin: 2.0        # a sample counts beyond clearance + this x the probe-noise r.m.s. (grazing orbits)

# Baseline: healthy statistics per speed band (learned from a healthy bag or the first minutes).
baseline:
  band_rpm: 50.0           # speed-band width
  max_band_distance: 1     # use a neighbouring band when the exact one is empty
  min_frames: 4            # a band needs this many healthy frames to be used
  sigma: 5.0               # a change must exceed mean + sigma * std of the healthy band ...
  ratio: 1.25              # ... and mean * ratio (a relative change) ...
  # ... and these absolute floors (fractions of 1X), per channel: shaft probes resolve far smaller
  # harmonics than housing velocity sensors (the oil film alone puts 4X-8X at ~1 of 1X on the housing).
  min_excess: {shaft: 0.01, bearing: 0.08}
  fractional_min: 0.03     # a new fractional component must reach 3 % of 1X
  h2_min_excess: 0.10      # 2X growth alone ("other", misalignment-like) must exceed healthy by 10 % of 1X
  sync_drop: 0.10          # 1X amplitude below (1 - this) x healthy: the stator carries load (rub-like only with other evidence)
  # 1X above (1 + this) x the healthy 1X at this speed, with no fractional growth: "other"
  # (unbalance/looseness-like; the oil film's harmonics grow with the orbit).  Rub limits 1X:
  # on the suite's tuning part no rubbing case had 1X more than 3.4 % (shaft) or 8.3 % (housing)
  # above healthy.  25 % more unbalance raises the shaft 1X by only 9-25 % depending on speed
  # (the oil film stiffens with the orbit), so a small unbalance change can stay under this
  # threshold: then it reads "normal" unless its harmonics grow too (3 of 78 look-alike cases,
  # all at 1600 rpm, read as mild rub without the clearance; README "Accuracy").  The stator
  # limits 1X (no rub raised it more than 8 %), so the threshold cannot go much lower.
  sync_rise: 0.12
  # Level from the spectra (when the orbit rule cannot grade it): the stator limits 1X more the
  # longer it is in contact, and impacts add harmonics.  Chosen on the suite's tuning part only
  # (grid search for accuracy, zero false alarms); 0 switches a criterion off.
  levels:
    shaft:   {moderate_sync_drop: 0.10, severe_sync_drop: 0.18, moderate_harmonic_ratio: 2.5, severe_harmonic_ratio: 0.0}
    bearing: {moderate_sync_drop: 0.10, severe_sync_drop: 0.34, moderate_harmonic_ratio: 0.0, severe_harmonic_ratio: 3.0}

# Absolute rules (no baseline at this speed).  The paper's thresholds are kept as indicators and
# reported, but on this machine the oil film alone exceeds several of them (see README), so the
# absolute verdict needs several independent rules to agree (the weights below).
absolute:
  # Each rule that fires adds its weight; the absolute verdict is "rub" when the weights of the
  # rules that fired sum to at least 1 (no single paper rule is trusted alone on this machine).
  weights:
    # 1/3 each: three independent paper rules must agree.  On the healthy simulated machine the
    # oil film alone trips two at once (e.g. 5X/6X > 30 % with clipping > 10 % at 1800 rpm).
    high_5x6x: 0.34
    h2_over_h1: 0.34
    h1_over_h2: 0.0        # 1X/2X < 5 holds on every healthy oil-film spectrum here: reported only
    fractional_high: 1.0   # fractional + high-order harmonics together: the paper's specific rub sign
    clipping: 0.34
    irregularity: 0.34
    reverse_1x: 0.34
    reverse_high: 0.0      # the healthy oil film already precesses backwards at 3X (MODEL.md): reported only
    angle_jump: 0.34
    slope_3x: 0.34
  high_5x6x: 0.30          # paper 4.1.1: 5X or 6X above 30 % of 1X
  h2_over_h1: 1.0          # paper 4.1.2: 2X > 1X for Omega in [0.88, 1.15] -> moderate
  h2_over_h1_omega: [0.88, 1.15]
  h1_over_h2: 5.0          # paper 4.1.2: 1X/2X < 5 for Omega < 1 -> mild
  fractional: 0.30         # paper 4.2: fractional (1/3X, 0.5X, 2/3X) ...
  fractional_high: 0.30    # ... together with high-order harmonics (4X-8X) -> rub, not looseness
  clipping: 0.10           # paper 4.2: clipping amplitude > 10 % of peak
  irregularity: 0.50       # paper 4.2: waveform irregularity > 50 % -> moderate or severe
  reverse_1x_min_ratio: 0.10   # paper 4.1.2: Rb(1X) < 0 counts when |Rb|/Ra exceeds this
  reverse_high_min: 0.10   # paper 4.1.1: reverse precession at 5X/6X counts when Ra(nX) > 10 % of 1X

# Temporal indicators.
angle_jump_deg: 30.0       # paper 4.1: vector-angle (alpha, 1X) jump between frames
slope_3x_per_100rpm: 0.02  # paper 4.1.2: growth of 3X/1X per 100 rpm during a run-up

# Vibration severity zones (separate statuses, not the rub verdict).
zones:
  # Bearing-housing velocity r.m.s., m/s, boundaries A/B, B/C, C/D.  Default: ISO 10816-1
  # class I (small machines) 0.71 / 1.8 / 4.5 mm/s; ISO 20816 groups differ, set yours.
  bearing_velocity_rms_m_s: [0.71e-3, 1.8e-3, 4.5e-3]
  # Shaft relative displacement peak-to-peak as fractions of the diametral clearance 2c
  # (A/B, B/C, C/D); used when rig/config has the clearance, else the absolute values below.
  shaft_pp_clearance_fraction: [0.40, 0.60, 0.80]
  shaft_pp_m: [50.0e-6, 100.0e-6, 150.0e-6]
