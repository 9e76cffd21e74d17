# /etc/rasidctl/config.yaml: the motion PC's configuration of rasidctl.service.
#
# Each key overrides the built-in default of the same name (rasidctl/
# defaults.yaml documents them all); a key left out keeps its default.  The
# values below are the defaults except runtime.device and runtime.realtime:
# replace the plant section with this machine's measured values.  After
# every edit:
#   /opt/rasidctl/bin/rasidctl check-config /etc/rasidctl/config.yaml
# SI units throughout.

plant:                  # this machine's beam (these are the paper's Table 1 values)
  m1: 8.0               # kg      base (motor carriage) mass
  m2: 2.55              # kg      beam + tip, lumped
  L: 0.526              # m       beam length, joint to tip
  r: 0.377              # m       joint to centre of mass of m2
  I: 0.4367             # kg m^2  moment of inertia of m2 about its centre of mass
  k: 32199.0            # N m/rad torsional stiffness at the joint
  b: 9.8863             # N m s/rad torsional damping at the joint

rates:                  # must equal what the drive announces (checked at the handshake: exit 12)
  control_hz: 1000      # Hz      host loop rate = the drive's tick rate
  pd_hz: 10000          # Hz      the drive's PD loop rate

actuator:              # the amplifier
  force_limit: 100.0    # N       the amplifier limit the drive announces (checked: exit 12)

pd:                     # the drive's PD gains, as it announces them (checked: exit 12)
  kp: 150000.0          # N/m     proportional gain
  kd: 1200.0            # N s/m   derivative gain

trajectory:             # what one start of the service runs
  cycles: 2             # number of 0 -> 55 mm -> 0 cycles per run
  presets:             # named moves (the built-in 55mm, restated)
    55mm:               # the move the service runs (rasidctl run --trajectory 55mm, the default)
      distance: 0.055   # m       travel of one move

runtime:                # the daemon (docs/operations.md explains every trip)
  device: /dev/rasid    # the drive's tty: the udev rule's symlink (deploy/99-rasid.rules)
  handshake_timeout: 3.0       # s      HELLO every 100 ms until the drive answers, else exit 11
  enable_timeout: 1.0          # s      ENABLE until the drive reports ENABLED, else exit 28
  link_timeout: 0.05           # s      no SENSOR frame for this long while enabled: link lost, exit 20
  tip_error_limit: 0.002       # m      |tip - reference| beyond this: trip, exit 22
  base_error_limit: 0.005      # m      |base - reference| beyond this: trip, exit 22
  travel: [-0.02, 0.08]        # m      base position allowed, relative to where it starts: else exit 23
  speed_limit: 1.0             # m/s    base speed beyond this: trip, exit 24
  saturation_limit: 0.25       # s      force at the amplifier limit this long: trip, exit 25
  camera_stale: 0.5            # s      no camera frame for this long while moving: the camera is stale
  camera_stale_policy: warn    # warn (continue on encoder + accelerometer) | trip (exit 27)
  stats_interval: 1.0          # s      one stats line in the journal per interval
  realtime:                    # applied before ENABLE and logged ("realtime"); refused ones are warnings
    sched_priority: 50         # SCHED_FIFO priority of the control thread (<= the unit's LimitRTPRIO=50)
    cpu_affinity: null         # e.g. [1] to pin the control thread to a CPU kept free (isolcpus=1); null: any
    lock_memory: true          # mlockall: no page faults in the loop (the unit sets LimitMEMLOCK=infinity)
