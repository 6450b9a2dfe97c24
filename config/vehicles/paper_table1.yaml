# Quadrotor with a cable-suspended load: the paper's Table I values (Yuan & Ryll,
# "Dual Quaternion Control of UAVs with Cable-suspended Load"), plus what a real quadrotor
# needs and the paper omits. Read by sitl_sim.plant.params.load_vehicle; every key is checked.
name: paper_table1

# --- from Table I of the paper ---
m_v_kg: 0.7                                  # UAV mass
m_l_kg: 0.05                                 # load mass (point mass)
cable_length_m: 0.3                          # massless, inextensible cable
inertia_diag_kg_m2: [0.005, 0.007, 0.006]    # J_v, body FLU axes
g_m_s2: 9.81

# --- not in the paper: chosen for a plausible 0.7 kg quadrotor (see docs/physics.md) ---
# A 330 mm-diagonal X frame (F330 class) has arms of about 0.165 m from the centre.
arm_length_m: 0.17
rotor_layout: x                              # PX4 "Quadrotor X" numbering and spin directions
# Max thrust per rotor: 4.6 N (about 470 gf, typical of a 2212-class motor on 8x4.5 props at
# 3S) gives 18.4 N total = 2.5x the loaded weight (7.36 N); hover alone at 37 % (MPC_THR_HOVER).
max_thrust_per_rotor_n: 4.6
# Thrust coefficient T = k_f w^2: 4.6 N at 1238 rad/s (11.8 krpm), in the range measured for
# 8-inch propellers.
thrust_coeff_n_s2_rad2: 3.0e-6
# Drag torque Q = k_m w^2; k_m / k_f = 0.015 m, inside the 0.006-0.025 m range of published
# rotor identifications for small quadrotors.
torque_coeff_nm_s2_rad2: 4.5e-8
# First-order motor (thrust) lag; small brushless motors with ESCs measure 0.02-0.05 s.
motor_time_constant_s: 0.025

# --- optional (these are the defaults) ---
uav_drag_coeff_n_s_m: 0.0                    # linear aerodynamic drag on the UAV, off as in the paper
load_drag_coeff_n_s_m: 0.0                   # linear drag on the load, off as in the paper
ground_friction_coeff: 0.5                   # Coulomb friction of the load on the ground

# --- PX4 parameters for runs on the real PX4 SITL (sitl-sim --px4; docs/px4_sitl.md) ---
# Applied at PX4's start as PX4_PARAM_<NAME>=value, so the real PX4 flies with the stand-in's tune
# (sitl_sim.plant.inner_loop.InnerLoopGains) and this vehicle's thrust and mixer geometry.
px4_params:
  MPC_THR_HOVER: 0.373          # m_v g / (4 * 4.6 N), as the stand-in reports
  THR_MDL_FAC: 0.0              # thrust linear in the command, as the plant's rotor model
  MC_ROLL_P: 12.0
  MC_PITCH_P: 12.0
  MC_YAW_P: 2.8
  MC_YAW_WEIGHT: 0.4
  MC_ROLLRATE_P: 0.4
  MC_ROLLRATE_I: 0.2
  MC_ROLLRATE_D: 0.006
  MC_PITCHRATE_P: 0.4
  MC_PITCHRATE_I: 0.2
  MC_PITCHRATE_D: 0.006
  MC_YAWRATE_P: 0.2
  MC_YAWRATE_I: 0.1
  # mixer: quad X, 0.17 m arms (0.1202 m along each body axis), FRD; KM = rotor drag torque per
  # thrust (0.015 m), positive for CCW rotors (1 front-right, 2 rear-left), negative for CW
  CA_ROTOR_COUNT: 4
  CA_ROTOR0_PX: 0.1202
  CA_ROTOR0_PY: 0.1202
  CA_ROTOR0_KM: 0.015
  CA_ROTOR1_PX: -0.1202
  CA_ROTOR1_PY: -0.1202
  CA_ROTOR1_KM: 0.015
  CA_ROTOR2_PX: 0.1202
  CA_ROTOR2_PY: -0.1202
  CA_ROTOR2_KM: -0.015
  CA_ROTOR3_PX: -0.1202
  CA_ROTOR3_PY: 0.1202
  CA_ROTOR3_KM: -0.015
