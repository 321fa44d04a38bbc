# rub_sim_node parameters (SI units). Load with RotorParams.load_yaml or -p params_file:=rub_sim_node/config/heavy_rub.yaml
disk_mass: 32.1
journal_mass: 4.0
housing_mass: 50.0
shaft_stiffness: 10400000.0
shaft_damping: 1050.0
support_stiffness_x: 2000000000.0
support_stiffness_y: 2500000000.0
support_damping_x: 450.0
support_damping_y: 500.0
contact_stiffness: 35000000.0
clearance_m: 8.0e-05
bearing_clearance_m: 0.00011
bearing_length_m: 0.012
bearing_radius_m: 0.025
viscosity_pa_s: 0.018
eccentricity_m: 0.00019
friction: 0.15
disk_radius_m: 0.1
rub_mode: annular
plate_angle_rad: 1.5707963267948966
plate_clearance_m: 0.00012
stator_ref_rpm: 1500.0
gravity: 9.80665
ramp_s: 0.05
max_eccentricity_ratio: 0.995
friction_v_eps: 0.001
bearing_model: oil
linear_bearing_k:
- 100000000.0
- 100000000.0
linear_bearing_c:
- 2000.0
- 2000.0
