# rest2rest workflow configuration. Every key is explained, with units, in config/README.md.
# SI units throughout: kg m^2, N m, N m/rad, N m s/rad, rad, s.

# Nominal plant: Table 1 of Kased & Singh (2010); beta is not in Table 1 (see config/README.md).
plant:
  J1: 0.00214   # kg m^2, disk 1 (motor, brake)
  J2: 0.01129   # kg m^2, disk 2
  k: 1.585      # N m/rad, spring
  fc: 0.1190    # N m, Coulomb friction on disk 1
  fs: 0.25      # N m, static friction on disk 1
  beta: 0.001   # N m s/rad, viscous damping of the spring (simulation only)

# System identification from encoder logs (issue 5, config/README.md, data/README.md).
identification:
  logs: data/encoder_logs   # directory of encoder logs (*.csv)
  counts_per_rev: 8192      # encoder counts per revolution (2048 cycles in quadrature)

design:
  plant: identified   # identified (results/identification/parameters.parquet) or nominal (plant: above)
  variants: [nonrobust, robust, minimax, rigid, zv, zvd]   # the paper's LPs, minimax and the baselines (config/README.md)
  dt: 0.005           # s, sample (hold) period of the rig's real-time loop
  umax: 0.6           # N m, largest motor torque (derivation in config/README.md)
  xf: 1.0             # rad, target rotation
  epsilon: 0.001      # breakaway margin (N m) and no-reversal margin (rad/s)
  objective: velocity_margin   # or spring_torque
  max_tf: 5.0         # s, horizon cap of the minimum-time search
  robust_to: [k]      # robust: parameters (of k, J1, J2) whose terminal sensitivity it zeroes; [k] is the paper's
  minimax:            # the minimax design over a box of model errors (config/README.md, docs/method.md)
    box: {k: 0.1, fc: 0.05}   # largest relative error of each boxed parameter (of k, fc, J1, J2; fs scales with fc)
    scenarios: grid           # grid (points per boxed parameter) or vertices (the box's corners and the nominal)
    points: 3                 # grid points per boxed parameter, odd
    tf_factor: 1.1            # N = ceil(tf_factor x the nonrobust design's minimal N)
    pareto:                   # the time-robustness trade-off (rest2rest pareto)
      factors: [1.0, 1.05, 1.1, 1.2, 1.3, 1.5]
      check_points: 9         # dense grid per boxed parameter on which the simulator measures the worst case

# Trial batch (issue 3): count trials of each design on the simulated rig (config/README.md).
trials:
  backend: sim        # sim (the simulator) or rig (the test bed over a serial port, trials.rig)
  count: 25           # trials per design, as in the paper
  seed: 2010          # seed of the trial-spread draws
  settle: 1.0         # s simulated/logged after the profile ends
  spread:             # magnitudes of the sim backend's trial-to-trial spread
    model_error:      # relative std of the true value about the model value, per trial
      J1: 0.01
      J2: 0.01
      k: 0.08
      fc: 0.01
      fs: 0.05
      beta: 0.3
    friction_drift: -0.02   # relative change of fc, fs from the first trial to the last (pad wear)
    ripple:
      amplitude: 0.01       # relative once-per-revolution friction ripple (warped disk)
      sectors: 16           # constant-friction sectors per revolution
    encoder_counts: 8192    # counts/rev (2048 cycles in quadrature)
    clock:
      scale: 1.0e-4         # relative std of the true sample period
      jitter: 1.0e-4        # s, std of each hold edge's latency
  correction:         # the trial with corrections (issue 20, config/README.md, docs/method.md section 11)
    moves: 0                # correction moves after the first move; 0: the paper's open-loop trial
    aim: 0.85               # the first move's target, fraction of xf (positive torque cannot move back)
    estimator: fc_k         # fc: the landing updates fc (fs scaled); fc_k: disk 2's ringing updates k first
    observe: 0.5            # s of encoder record after disk 1 sticks, before the next move is designed
    variant: auto           # the correction LP: nonrobust (damped model), robust, or auto (robust where k is not told)
    tf_factor: 1.1          # a correction's samples over its minimal N (velocity margin against sticking)
    stop:
      counts: 1             # no correction for a remaining distance below this many encoder counts
      fc_tolerance: 0.01    # relative fc uncertainty: no correction whose predicted error exceeds the distance
    wait: 0.05              # s between the window and a correction: the estimate and LP's time (docs/rig.md)
  rig:                # the rig backend's links and limits (issues 6 and 14, config/README.md)
    port: /dev/ttyUSB0      # pyserial URL: a device, socket://host:port, or the rig-emulator's pty
    baud: 19200             # bit/s, 8N1: the drivers show 9600 and 19200, none higher
    node: 1                 # controller node number
    timeout: 0.1            # s, on every read and write (a missing reply is a fault after this)
    reply_latency: 0.033    # s per query, for the budget at load: the EPICS driver's wait (the probe measures it)
    sd: null                # SD n sent before the probe (reply delay, n x 500 us; Overbot sends 0); null: leave it
    status_every: 0         # read the status word every n ticks; 0: before and after each trial only
    late_tolerance: 0.2     # a tick is late when sent more than this fraction of dt after its deadline
    max_late_ticks: 3       # late ticks a trial may have
    max_speed: 100.0        # rad/s; an encoder step above max_speed x dt in one tick is a jump
    between: prompt         # between trials: prompt (operator), home (position move back) or none
    probe_rounds: 100       # link probe before each batch: rounds of POS, EP and ST round trips
    rt_priority: 50         # SCHED_FIFO priority of the trial loop where permitted (memory locked too); 0: none
    encoders:               # where the two encoders are read each tick
      source: controller    # controller (POS, EP) or counter (a separate quadrature counter, its own link)
      port: /dev/ttyUSB1    # the counter's pyserial URL (source: counter)
      baud: 115200          # the counter's bit/s, 8N1
      reply_latency: 1.0e-4 # s, the counter's turnaround (budget at load; the probe measures it)
    torque:                 # torque = Kt x current; current limit: ANO code from the calibration below
      kt: 0.0375            # N m/A, torque constant (MicroMo 4490 024B datasheet; check yours)
      ano:                  # current (A) -> ANO code, piecewise linear; valid from the first to the last current
        amps: [0.1, 2.3]    # the EPICS driver's line ANO = 0.865909 mA + 2103.431, "from a graph in the manual"
        codes: [2190.0219, 4095.0217]
        zero: 2103          # ANO code of zero current (the EPICS line at 0 A): sent before every DI
      max_current: 2.3      # A; a profile needing more is refused (as one outside the ANO table)
      home_current: 2.0     # A, current limit of the homing move (between: home)
      velocity: 10000       # rpm, the saturating velocity command (never reached)
      pwm_limit: 1000       # SM value set before each trial

# Robustness to model error (issue 11, config/README.md): every design on the model plant with one
# parameter (or a pair, for the map) scaled by (1 + e), e on a grid over [-span, span]; exact simulator.
robustness:
  parameters: [k, fc, J1, J2]   # the curves (of J1, J2, k, fc, fs, beta; fs scales with fc)
  span: 0.3           # largest relative error, in (0, 1)
  points: 61          # grid points, odd (the grid holds e = 0)
  settle: 1.0         # s simulated after each profile
  map:
    parameters: [k, fc]           # the two errors of the map
    variants: [nonrobust, robust] # the designs mapped
  tolerance:          # the insensitivity widths: final error and residual vibration energy within these
    position_pct: 5.0 # % of xf, disk 1's final error
    energy: 1.0e-3    # J, residual vibration energy once disk 1 has stopped for good

# Statistics of each batch and the robust-vs-nonrobust comparison (issue 4, config/README.md).
statistics:
  rest_band: 0.02     # rad: a disk is at rest once it stays this close to its steady state (2 % of xf)
  bootstrap:
    samples: 10000    # bootstrap resamples of the trials for the 95 % CIs
    seed: 2010        # seed of the bootstrap draws
