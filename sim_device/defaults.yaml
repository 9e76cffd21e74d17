# rasid-sim defaults. SI units everywhere (m, kg, s, rad, N); device units only
# on the wire. `rasid-sim --config FILE` overrides these key by key; unknown
# keys and bad values are refused (exit 2) naming the key path.

seed: 1                   # master seed of every random stream (noise, jitter, faults)
profile: ideal            # ideal (the paper's model) | realistic | effect+effect (sim_device/profile.py)

plant:                    # the TRUE machine (default: paper Table 1)
  m1: 8.0                 # base mass [kg]
  m2: 2.55                # beam + tip mass [kg]
  L: 0.526                # pivot to tip [m]
  r: 0.377                # pivot to beam centre of mass [m]
  I: 0.4367               # beam moment of inertia about its centre of mass [kg m^2]
  k: 32199.0              # torsional stiffness [N m/rad]
  b: 9.8863               # torsional damping [N m s/rad]
  small_angle: false      # true: linearised pendulum (exactly Eq. 4 under ZOH)
  substeps: 1             # plant integration steps per PD sub-step (>= 1)
  x1_0: 0.0               # initial base position [m]
  theta_0: 0.0            # initial beam angle [rad]

drive:
  tick_rate: 1000         # SENSOR rate [Hz]
  pd_substeps: 10         # PD sub-steps per tick (10 kHz loop)
  kp: 150000.0            # PD proportional gain [N/m]
  kd: 1200.0              # PD derivative gain [N s/m]
  force_limit: 100.0      # current-mode amplifier clamp [N]
  encoder_resolution: 1.0e-6   # [m/count]
  watchdog_ticks: 5       # consecutive ENABLED ticks without a setpoint -> WATCHDOG
  travel_min: -0.05       # lower travel limit [m]
  travel_max: 0.15        # upper travel limit [m]
  stop_decel: 5.0         # safe stop: deceleration limit [m/s^2] (sim_device/stop.py)
  estop_decel: 6.0        # ESTOP deceleration limit [m/s^2] (peak force 96 N measured, docs/emulator.md)
  stop_jerk: 200.0        # safe stop: jerk limit [m/s^3]
  estop_jerk: 300.0       # ESTOP jerk limit [m/s^3]
  stop_hold: 0.05         # hold at least this long at rest before power-off [s]
  stop_hold_max: 1.0      # ... and at most this long (power-off even if not at rest) [s]
  rest_speed: 0.0002      # at rest: speed (line fit over 16 ticks) below this [m/s] ...
  rest_force: 1.5         # ... and mean force below this [N] ...
  rest_ticks: 30          # ... for this many consecutive ticks (about one beam period)
  stop_margin: 1.0e-4     # a stop never ends closer than this to a travel limit [m]
  status_every: 100       # STATUS period [ticks] (10 Hz)
  start_tick: 0           # first tick counter value (e.g. 4294966296 to test wrap-around)
  device_serial: 1
  device_name: RASIDSIM   # at most 8 ASCII characters
  plan_depth: 512         # protocol 1.1: PD targets held ahead (PLAN) [ticks], a multiple of 16; 0: no plan
  host_silence: 0.25      # with a plan: no host frame for this long -> WATCHDOG [s]

accelerometer:
  noise_std: 0.04909      # [m/s^2]  (sqrt of Table 2's 2.41e-3)
  range_g: 4.0            # full scale +/- [g]
  bits: 16                # ADC bits (scale = range / 2^(bits-1) = 122070 ng/LSB)

camera:
  rate: 30.0              # [Hz] (0 = no camera)
  delay: 0.025            # capture -> CAMERA frame [s] (a whole number of ticks)
  noise_std: 45.06e-6     # [m]  (sqrt of Table 2's 2.03e-9)

usb:
  latency: 0.002          # drive -> host delay of SENSOR/CAMERA/FAULT/STATUS [s]
  jitter: 0.0003          # +/- half-width of the latency jitter [s] (realtime only)
  jitter_dist: uniform    # uniform | normal (std = jitter/2, truncated at +/- jitter)
  rx_latency: 0.0         # extra host -> drive delay [s] (realtime only)

clock:
  mode: realtime          # realtime | lockstep
  lockstep_timeout: 0.05  # lockstep: advance anyway after this wall time [s]
  linger: 0.1             # host gone / SIGTERM: keep ticking this long after the drive powered off [s]
  spin: 0.0002            # realtime: sleep until this long before a deadline, then spin [s]
  freeze_threshold: 0.002 # realtime: a tick later than this is an emulator freeze [s]
  rt_priority: 0          # realtime: SCHED_FIFO priority (0 = normal scheduling)

realistic:                # model errors of the non-ideal profiles; each acts only when the
                          # profile turns its effect on. Sources: docs/emulator.md §2 "Profiles".
  friction_coulomb: 4.0   # friction: sliding (Coulomb) friction [N]
  friction_static: 5.0    #   breakaway (stiction) force [N], >= friction_coulomb
  friction_viscous: 15.0  #   viscous coefficient [N s/m]
  cogging_amplitude: 2.0  # cogging: peak of the force ripple [N]
  cogging_pitch: 0.03     #   its period in the base position (magnetic pitch) [m]
  cogging_phase: 0.0      #   phase at x1 = 0 [rad]
  force_constant: 0.95    # force-constant: applied / commanded force
  mode2_frequency: 304.1  # mode2: frequency with the base held [Hz] (clamped-free beam + tip mass)
  mode2_damping: 0.01     #   damping ratio
  mode2_participation: -0.1838   # tip participation p (q'' + 2 z w q' + w^2 q = -p x1'')
  mode2_effective_mass: 0.3464   # effective modal mass [kg]
  accel_bias: 0.1         # accel-bias: constant bias [m/s^2]
  accel_bandwidth: 1000.0 # accel-filter: corner frequency of the low-pass [Hz] (ADXL50: one pole, ~1 kHz)
  accel_filter_order: 1   #   1: the sensor's own pole; 2: a two-pole post filter (datasheet: 10-300 Hz)
  accel_damping: 0.7071   #   damping ratio of a 2nd-order filter (Butterworth)
  camera_jitter: 0.003    # camera-jitter: +/- half-width of the frame delay's jitter [s] (whole ticks)

faults: []                # fault injection: spec strings or mappings, see docs/emulator.md
