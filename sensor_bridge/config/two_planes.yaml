# Drive-end and non-drive-end bearings as two measurement planes (namespaces de/ and nde/),
# industrial X/Y probes at 45 degrees either side of vertical, one shared keyphasor.
fs_hz: 5120
frame_size: 1024
channels:
  - {name: de_x,   column: 0, sensitivity: 200 mV/mm, gap_voltage_v: -10.0, full_scale_v: 24.0}
  - {name: de_y,   column: 1, sensitivity: 200 mV/mm, gap_voltage_v: -10.0, full_scale_v: 24.0}
  - {name: nde_x,  column: 2, sensitivity: 200 mV/mm, gap_voltage_v: -10.0, full_scale_v: 24.0}
  - {name: nde_y,  column: 3, sensitivity: 200 mV/mm, gap_voltage_v: -10.0, full_scale_v: 24.0}
  - {name: de_acc_x, column: 4, sensitivity: 3.94 mV/g, full_scale_v: 5.0}
  - {name: de_acc_y, column: 5, sensitivity: 3.94 mV/g, full_scale_v: 5.0}
  - {name: tach,   column: 6, quantity: tach}
planes:
  - {name: de,  shaft: [de_x, de_y],   bearing: [de_acc_x, de_acc_y], tach: tach, probe_angles_deg: [45, 135], bearing_angles_deg: [0, 90]}
  - {name: nde, shaft: [nde_x, nde_y], tach: tach, probe_angles_deg: [45, 135]}
speed: {source: tach, threshold_v: 2.5}
