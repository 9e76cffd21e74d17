# rasidctl built-in defaults.  A user file given with --config overrides these
# key by key; every key is validated once at load (rasidctl/config/schema.py).
# SI units throughout.  Bounds are given as (lo..hi) where a key has them; a
# file is read only if it is a regular file of at most 256 KiB, nested at
# most 20 levels, with at most 100 aliases (rasidctl/config/files.py).

plant:                  # pendulum model, paper Table 1; a design these values make impossible exits 3
  m1: 8.0               # kg      base (motor carriage) mass (> 0 .. 1e4)
  m2: 2.55              # kg      beam + tip, lumped (> 0 .. 1e4)
  L: 0.526              # m       beam length, joint to tip (> 0 .. 10)
  r: 0.377              # m       joint to centre of mass of m2 (> 0 .. L: it lies on the beam)
  I: 0.4367             # kg m^2  moment of inertia of m2 about its centre of mass (> 0 .. 1e5)
  k: 32199.0            # N m/rad torsional stiffness at the joint (> 0 .. 1e9)
  b: 9.8863             # N m s/rad torsional damping at the joint (0 .. 1e6)

rates:
  control_hz: 1000      # host loop (setpoints, estimator), paper: 1 kHz (1..65535: uint16 on the wire)
  pd_hz: 10000          # RASID PD loop, paper: 10 kHz (a multiple of control_hz; 1..65535)

actuator:
  force_limit: 100.0    # N       current-mode amplifier limit, paper: 100 N (> 0 .. 2e6)

pd:                     # RASID PD gains (the paper gives none; docs/decisions.md)
  kp: 150000.0          # N/m     proportional gain (> 0 .. 1e9)
  kd: 1200.0            # N s/m   derivative gain (0 .. 1e7)

drive:                  # what the drive does besides the beam; rasidctl identify --out measures and writes it
                        # (commanded-force units; docs/identification.md, docs/commissioning.md)
  accel_bias: 0.0       # m/s^2   accelerometer offset, subtracted from each reading before it is fused (-2 .. 2)
  friction_coulomb: 0.0 # N       base Coulomb friction: the pre-motion check adds it to the force the move needs (0 .. 1e4);
                        #         the loop itself cancels friction through the estimator's disturbance state
  friction_viscous: 0.0 # N s/m   base viscous friction, the same (0 .. 1e5)
  accel_lag: 0.0        # s       the accelerometer's low-pass time constant: the estimator models its reading as
                        #         the tip acceleration through that pole (0 .. 0.001; 0: read as it is, Eq. 5)

design:                 # sliding surface (LQR in regular form) and Eq. 12 gains
  q: [0.0, 100.0, 0.01] # diagonal of Q (order n-1) or a full 3x3 matrix (elements within +-1e12)
  r: 0.01               # input weight (scalar, > 0 .. 1e12)
  eps: 5.0              # Eq. 12 margin epsilon added to / subtracted from gamma (> 0 .. 1e9)
  method: foh           # discretisation of the design model: foh | zoh
  surface: lqr          # lqr | poles (pole placement of the sliding dynamics)
  sliding_poles: null   # z-plane poles (3) when surface = poles, e.g. [0.9, 0.8, 0.7]

control:                # the control laws (rasidctl/method/laws.py); --controller picks one
  law: null             # the law run when no --controller names one (null: vsc); rasidctl commission writes it
  reaching_rate: 0.3    # vsc: lambda in sigma(k+1) = (1 - lambda) sigma(k); 1.0 = the paper's Eq. 12 law
  reference: model      # vsc/lqr: model (flat full-state reference + force feed-forward) | paper ([x_d x_d v_d v_d])
  on_time: true         # vsc/lqr: the feed-forward force and Eq. 13's base of the instant the drive's PD meets the
                        # setpoint (0.9 ms ahead); false: the paper's timing, each force reached a tick late (rasidctl/method/pd_reference.py)
  lqr_q: [0.0, 1.0e8, 1.0, 0.0]  # lqr: diagonal state weight (x1, x2, v1, v2; each 0 .. 1e12)
  lqr_r: 1.0e-4         # lqr: input weight (> 0 .. 1e12)
  setpoint_resolution: 1.0e-6  # m   setpoint quantum on the wire (Eq. 13 rounds to it; 0 .. 1e-3)
  # pd and the shapers: the drive's PD (pd.kp, pd.kd) on the tip trajectory, setpoint on time, with
  # feed-forward F = pd_accel_ff * a + pd_velocity_ff * v through the setpoint (rasidctl/method/pd_reference.py)
  pd_accel_ff: null     # kg      acceleration feed-forward mass (0 .. 1e4); null: the rigid moving mass plant.m1 + plant.m2
  pd_velocity_ff: 0.0   # N s/m   velocity (viscous) feed-forward (-1e5 .. 1e5); the model has no base friction
  # shaper-zv | -zvd | -ei | -mzv: input shaping of the tip trajectory at a mode (rasidctl/method/shaping.py)
  shaper_hz: null       # Hz      mode frequency (1 .. 1000); null: the beam mode under the drive's PD (33.7 Hz with the defaults)
  shaper_damping: null  # -       mode damping ratio (0 .. 0.4); null: that mode's (0.078 with the defaults)
  shaper_tolerance: 0.05  # -     shaper-ei: residual vibration allowed at the mode (> 0 .. 0.2; Klipper's 1/20)
  learning:             # vsc, lqr, ff: a feed-forward correction learned across the cycles of a repeated move
                        # from each cycle's tip error as the camera measures it; rasidctl/method/learning.py,
                        # docs/learning.md. Off until it has earned it (rasidctl commission leaves it off).
    enabled: false
    gain: 0.03          # -       the estimate's gain once the cycles agree (> 0 .. 1; 1: each cycle's fit as it is)
    q_filter_hz: 8.0    # Hz      the correction's and the error's zero-phase low-pass (0.5 .. 100; below the beam mode)
    max_correction_N: 20.0  # N   largest learned correction force (> 0 .. 1e4); the pre-motion check counts it

estimator:              # multirate Kalman filter, paper Table 2 (docs/estimator.md)
  camera_hz: 30.0       # Hz      vision measurement rate (predicts capture ticks; > 0 .. 65535)
  camera_delay: 0.025   # s       vision measurement delay (nominal; 0 .. 1)
  sensor_delay: 0.002   # s       encoder / accelerometer transport delay (USB; 0 .. 0.1)
  input_noise: 2.0      # N       force noise std: Q = Γ (input_noise)^2 Γ^T; the paper (Table 2) used 0.01, which makes the filter reject the encoder (docs/estimator.md)
  disturbance_noise: 100.0  # N/s^0.5 a fifth state: the force the drive does not report (friction, cogging, k_f),
                          #         a random walk of this intensity (0: none, the paper's 4 states; 0 .. 1e6;
                          #         rasidctl/estimator/model.py, docs/estimator.md "A drive with model error")
  disturbance_initial: 5.0  # N     its initial standard deviation (> 0 .. 1e4)
  measurement_variances: [2.08e-12, 1.0, 2.03e-9]  # encoder m^2, accel (m/s^2)^2, camera m^2; Table 2's accel
                          #         2.41e-3 is the sensor's noise alone, 1.0 covers what the model lacks (a second
                          #         mode, the sensor's band limit, its bias): docs/estimator.md
  gate_sigma: 5.0       # innovation gate: reject a measurement beyond this many standard deviations
  window: 64            # ticks of history kept for late camera frames (must exceed the camera delay; 2..100000)
  accel_range: 39.2266  # m/s^2   readings at or beyond the +-4 g range are clipped: not used

sensors:                # the simulated sensors of level 3 (the truth, not the filter's belief)
  encoder_resolution: 1.0e-6  # m       encoder quantisation
  accel_noise: 0.04909        # m/s^2   accelerometer noise std (sqrt of Table 2's 2.41e-3)
  accel_range: 39.2266        # m/s^2   +-4 g
  camera_noise: 4.506e-5      # m       camera noise std (sqrt of Table 2's 2.03e-9)
  camera_hz: 30.0             # Hz      (> 0 .. 65535)
  camera_delay: 0.025         # s       (0 .. 1)
  sensor_delay: 0.0           # s       encoder/accelerometer transport delay (0: as the paper's level 3; 0 .. 0.1)
  seed: 1                     # random seed of the sensor noise (0 .. 2^63 - 1)

trajectory:             # jerk-limited point-to-point motion, repeated; every trajectory (preset, <N>mm
                        # or CSV file) lasts at most 600 s and 600000 control ticks, moves at most 1 m
  vmax: 0.5             # m/s     (> 0 .. 10)
  amax: 5.0             # m/s^2   (> 0 .. 1000)
  jmax: 100.0           # m/s^3   (> 0 .. 1e6)
  dwell: 0.2            # s       rest at each end of a move (0 .. 600)
  cycles: 2             # number of 0 -> D -> 0 cycles (1..10000)
  presets:              # named moves; unset limits fall back to the values above
    55mm:
      distance: 0.055   # m       the paper's 0 <-> 55 mm move (> 0 .. 1)

runtime:                # the daemon, rasidctl run (docs/operations.md)
  device: null          # tty of the drive, e.g. /dev/rasid (no NUL, <= 4095 bytes); null: start the built-in emulator on a pty
  handshake_timeout: 3.0       # s      HELLO repeated every 100 ms until answered (> 0 .. 60)
  enable_timeout: 1.0          # s      ENABLE until SENSOR reports ENABLED (> 0 .. 60)
  link_timeout: 0.05           # s      no SENSOR frame for this long while enabled: link lost (> 0 .. 10)
  setpoint_lead: 6             # ticks  a setpoint computed from sample k acts at tick k + lead (scheduled; USB ≈ 3)
  bridge_ticks: 9              # ticks  a 1.0 drive (no plan): also schedule the planned setpoint this far beyond the lead (0: off)
  plan_ticks: 300              # ticks  a 1.1 drive with a plan: keep its open-loop targets this far beyond the lead, so a host stall shorter than this costs accuracy, not the run (0: off; capped at the drive's depth)
  settle: 0.3                  # s      hold before the trajectory (the estimator converges; 0 .. 60)
  final_hold: 0.2              # s      hold after the trajectory, before DISABLE (0 .. 60)
  stop_deceleration: 5.0       # m/s^2  controlled stop after a trip or a signal: acceleration limit
  stop_jerk: 300.0             # m/s^3  controlled stop: jerk limit (docs/reliability.md: 100 stops 2x longer, 1000 saturates the force and shakes the beam)
  drive_stop_deceleration: 5.0 # m/s^2  the drive's own safe stop, from its documentation (the emulator: docs/emulator.md §2); the motion check covers it
  drive_stop_jerk: 200.0       # m/s^3  ... and its jerk limit
  max_sensor_gap: 20           # ticks  a SENSOR tick jump beyond this (or ticks running backwards) trips 29 (1..1000)
  tip_error_limit: 0.002       # m      |x2 - x2_d| beyond this: trip
  base_error_limit: 0.005      # m      |x1 - x1_d| beyond this: trip
  travel: [-0.02, 0.08]        # m      base position relative to the start position
  speed_limit: 1.0             # m/s    |x1'| beyond this: trip
  accel_limit: 20.0            # m/s^2  the base acceleration a planned motion may ask for (checked before ENABLE)
  saturation_limit: 0.25       # s      continuous time at the force limit
  outlier_limit: 0.5           # fraction of the last 100 ticks with an encoder/accelerometer outlier
  sensor_reject_limit: 0.2     # fraction of the last 100 ticks with a sensor's reading implausible or clipped: that sensor failed (26)
  camera_stale: 0.5            # s      no camera frame for this long while running
  camera_stale_policy: warn    # warn | trip
  stats_interval: 1.0          # s      one stats log line per interval (> 0 .. 3600)
  realtime:                    # opt-in real-time hardening, applied before ENABLE and logged (docs/operations.md)
    sched_priority: null       # 1..99: SCHED_FIFO priority of the control thread; null: leave the scheduling as it is
    cpu_affinity: null         # list of CPUs for the control thread, e.g. [1]; null: leave it as it is
    lock_memory: false         # true: mlockall(MCL_CURRENT | MCL_FUTURE); needs LimitMEMLOCK=infinity or CAP_IPC_LOCK

tuned:                  # per law, applied over the defaults when that law runs (rasidctl/config/schema.py load_config:
                        # defaults <- tuned[law] <- --config file <- flags); the file may override them.
                        # Written by `rasidctl tune --controller LAW --verify`, then `... --tune-model --verify`
                        # from that (seed 0, 8 generations, popsize 5; docs/tuning.md has the procedure and
                        # the results). A law's plant: here is its tuned model of the packaged beam; a file's
                        # plant: replaces it key by key (identify and commission write every key).
  pd:
    pd: {kp: 289400.0, kd: 439.0}
    control: {pd_accel_ff: 14.86}
  ff:
    pd: {kp: 660300.0, kd: 1009.0}
    plant: {m2: 2.8101, k: 30282.4}
  shaper-zv:
    pd: {kp: 196500.0, kd: 378.1}
    control: {shaper_hz: 40.23, shaper_damping: 0.1273, pd_accel_ff: 10.73}
  shaper-zvd:
    pd: {kp: 306100.0, kd: 1365.0}
    control: {shaper_hz: 52.02, shaper_damping: 0.1214, pd_accel_ff: 9.277}
  shaper-ei:
    pd: {kp: 322400.0, kd: 259.9}
    control: {shaper_hz: 59.01, shaper_damping: 0.05633, pd_accel_ff: 10.72}
  shaper-mzv:
    pd: {kp: 289600.0, kd: 567.1}
    control: {shaper_hz: 43.16, shaper_damping: 0.2759, pd_accel_ff: 10.31}
  lqr:
    control:
      lqr_q: [0.0, 25100000.0, 685.9, 0.04661]
      lqr_r: 4.538e-06
  vsc:
    design:
      q: [0.0, 214.6, 0.0008319]
      r: 0.0508
      eps: 1.476
    control: {reaching_rate: 0.5459}
  vsc-paper:  # the paper's law and design on its 4-state filter, Table 2's variances (not tuned: docs/tuning.md)
    estimator:
      disturbance_noise: 0.0
      measurement_variances: [2.08e-12, 0.00241, 2.03e-9]
