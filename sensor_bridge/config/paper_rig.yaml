# The paper's rig: eddy-current probes (200 mV/mm) X/Y at the disk, magnetoelectric velocity
# sensors (50 mV/(mm/s)) X/Y on the bearing housing, a once-per-rev keyphasor, fs = 5120 Hz.
# Column names are those of the acquisition export; edit them (or use 0-based indices).
fs_hz: 5120
frame_size: 1024
accel_highpass_hz: 2.0
source: {delimiter: ',', header: true}
channels:
  - {name: shaft_x,   column: disk_x,    sensitivity: 200 mV/mm, gap_voltage_v: -10.0, full_scale_v: 24.0}
  - {name: shaft_y,   column: disk_y,    sensitivity: 200 mV/mm, gap_voltage_v: -10.0, full_scale_v: 24.0}
  - {name: bearing_x, column: housing_x, sensitivity: 50 mV/(mm/s), full_scale_v: 10.0}
  - {name: bearing_y, column: housing_y, sensitivity: 50 mV/(mm/s), full_scale_v: 10.0}
  - {name: tach,      column: keyphasor, quantity: tach}
planes:
  - name: ''
    shaft: [shaft_x, shaft_y]
    bearing: [bearing_x, bearing_y]
    tach: tach
    probe_angles_deg: [0, 90]      # X horizontal, Y vertical; industrial +-45 deg probes: [45, 135]
    bearing_angles_deg: [0, 90]
    rotation: ccw                  # x to y; 'cw' mirrors x so that forward precession keeps Rb > 0
speed: {source: tach, threshold_v: 2.5, edge: rising, pulses_per_rev: 1, lost_after_revs: 3}
metadata:
  clearance_m: 0.12e-3
  first_critical_speed_rad_s: 272.3
  rig: paper rotor test rig
