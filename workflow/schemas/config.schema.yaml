$schema: "https://json-schema.org/draft/2020-12/schema"
description: rest2rest workflow configuration (config/README.md explains every key)
type: object
additionalProperties: false
required: [plant, identification, design, trials, robustness, statistics]
properties:
  plant:
    description: nominal plant parameters, SI units
    type: object
    additionalProperties: false
    required: [J1, J2, k, fc, fs, beta]
    properties:
      J1: {type: number, exclusiveMinimum: 0, description: "inertia of disk 1, kg m^2"}
      J2: {type: number, exclusiveMinimum: 0, description: "inertia of disk 2, kg m^2"}
      k: {type: number, exclusiveMinimum: 0, description: "spring stiffness, N m/rad"}
      fc: {type: number, minimum: 0, description: "Coulomb friction on disk 1, N m"}
      fs: {type: number, minimum: 0, description: "static friction on disk 1, N m (>= fc)"}
      beta: {type: number, minimum: 0, description: "viscous damping of the spring, N m s/rad"}
  identification:
    type: object
    additionalProperties: false
    required: [logs, counts_per_rev]
    properties:
      logs: {type: string, minLength: 1, description: "directory of encoder logs (*.csv)"}
      counts_per_rev: {type: integer, minimum: 4, description: "encoder counts per revolution"}
  design:
    type: object
    additionalProperties: false
    required: [plant, variants, dt, umax, xf, epsilon, objective, max_tf, robust_to, minimax]
    properties:
      plant: {enum: [identified, nominal], description: "the plant the designs use"}
      variants:
        type: array
        minItems: 1
        uniqueItems: true
        items: {type: string, description: "a design variant: one of rest2rest.design.spec.VARIANTS (checked at load)"}
      dt: {type: number, exclusiveMinimum: 0, maximum: 1, description: "sample period, s"}
      umax: {type: number, exclusiveMinimum: 0, description: "largest motor torque, N m (> fs + epsilon)"}
      xf: {type: number, exclusiveMinimum: 0, description: "target rotation, rad"}
      epsilon: {type: number, exclusiveMinimum: 0, description: "constraint margin, N m and rad/s"}
      objective: {type: string, description: "secondary objective: one of rest2rest.design.spec.OBJECTIVES (checked at load)"}
      max_tf: {type: number, exclusiveMinimum: 0, description: "horizon cap, s"}
      robust_to: {type: array, minItems: 1, items: {type: string}, description: "robust: parameters of zero terminal sensitivity (checked at load)"}
      minimax:
        description: the minimax design (bounds checked at load by rest2rest.design.minimax)
        type: object
        additionalProperties: false
        required: [box, scenarios, points, tf_factor, pareto]
        properties:
          box: {type: object, minProperties: 1, additionalProperties: {type: number}, description: "parameter: largest relative error"}
          scenarios: {type: string, description: "grid or vertices"}
          points: {type: integer, description: "grid points per boxed parameter, odd"}
          tf_factor: {type: number, description: "N = ceil(tf_factor x N_min(nonrobust))"}
          pareto:
            type: object
            additionalProperties: false
            required: [factors, check_points]
            properties:
              factors: {type: array, minItems: 1, items: {type: number}, description: "tf factors of the trade-off"}
              check_points: {type: integer, minimum: 2, description: "dense check grid per boxed parameter"}
  trials:
    type: object
    additionalProperties: false
    required: [backend, count, seed, settle, spread, correction, rig]
    properties:
      backend: {enum: [sim, rig], description: "where trials run: the simulator or the test bed"}
      count: {type: integer, minimum: 1, maximum: 100000, description: "trials per design"}
      seed: {type: integer, minimum: 0, description: "seed of the spread draws"}
      settle: {type: number, description: "window after the profile, s; in [0, 60], checked by rest2rest.trials.batch"}
      spread:
        description: >-
          magnitudes of the sim backend's trial spread; their bounds are defined once, in
          rest2rest.trials.spread, and checked at load
        type: object
        additionalProperties: false
        required: [model_error, friction_drift, ripple, encoder_counts, clock]
        properties:
          model_error:
            description: relative std of each true parameter about the model value
            type: object
            additionalProperties: false
            required: [J1, J2, k, fc, fs, beta]
            properties:
              J1: {type: number}
              J2: {type: number}
              k: {type: number}
              fc: {type: number}
              fs: {type: number}
              beta: {type: number}
          friction_drift: {type: number, description: "relative, first to last trial"}
          ripple:
            type: object
            additionalProperties: false
            required: [amplitude, sectors]
            properties:
              amplitude: {type: number, description: "relative"}
              sectors: {type: integer}
          encoder_counts: {type: integer, description: "counts per revolution"}
          clock:
            type: object
            additionalProperties: false
            required: [scale, jitter]
            properties:
              scale: {type: number, description: "relative std of the period"}
              jitter: {type: number, description: "std of the edge latency, s (< dt/6)"}
      correction:
        description: >-
          the trial with corrections: a first move, then up to `moves` correction moves designed
          from the encoders; bounds defined once, in rest2rest.trials.correction, and checked at load
        type: object
        additionalProperties: false
        required: [moves, aim, estimator, observe, variant, tf_factor, stop, wait]
        properties:
          moves: {type: integer, description: "correction moves after the first; 0: the paper's trial"}
          aim: {type: number, description: "the first move's target, fraction of xf"}
          estimator: {type: string, description: "what the landing and the ringing update: fc or fc_k"}
          observe: {type: number, description: "s of encoder record after disk 1 sticks"}
          variant: {type: string, description: "the correction LP's variant"}
          tf_factor: {type: number, description: "a correction's samples over its minimal N"}
          stop:
            type: object
            additionalProperties: false
            required: [counts, fc_tolerance]
            properties:
              counts: {type: integer, description: "no correction below this many encoder counts"}
              fc_tolerance: {type: number, description: "relative fc uncertainty of the predicted error"}
          wait: {type: number, description: "s between the window and a correction (its estimate and LP)"}
      rig:
        type: object
        additionalProperties: false
        required: [port, baud, node, timeout, reply_latency, sd, status_every, late_tolerance, max_late_ticks,
                   max_speed, between, probe_rounds, rt_priority, encoders, torque]
        properties:
          port: {type: string, minLength: 1, description: "pyserial URL of the controller's port"}
          baud: {type: integer, minimum: 300, description: "bit/s"}
          node: {type: integer, minimum: 0, maximum: 9999}
          timeout: {type: number, exclusiveMinimum: 0, maximum: 10, description: "s, per read and write"}
          reply_latency: {type: number, minimum: 0, maximum: 1, description: "s per query (budget at load)"}
          sd: {type: [integer, "null"], minimum: 0, description: "SD value sent before the probe (500 us units); null: none"}
          status_every: {type: integer, minimum: 0, description: "ticks between status reads; 0: per trial only"}
          late_tolerance: {type: number, exclusiveMinimum: 0, maximum: 1, description: "fraction of dt"}
          max_late_ticks: {type: integer, minimum: 0}
          max_speed: {type: number, exclusiveMinimum: 0, description: "rad/s, encoder jump threshold"}
          between: {enum: [prompt, home, none]}
          probe_rounds: {type: integer, minimum: 1, maximum: 10000, description: "rounds of POS, EP, ST round trips"}
          rt_priority: {type: integer, minimum: 0, maximum: 99, description: "SCHED_FIFO priority of the loop; 0: none"}
          encoders:
            type: object
            additionalProperties: false
            required: [source, port, baud, reply_latency]
            properties:
              source: {enum: [controller, counter], description: "the controller's POS and EP, or a separate counter"}
              port: {type: string, minLength: 1, description: "pyserial URL of the counter"}
              baud: {type: integer, minimum: 300, description: "bit/s of the counter"}
              reply_latency: {type: number, minimum: 0, maximum: 1, description: "s, the counter's turnaround"}
          torque:
            type: object
            additionalProperties: false
            required: [kt, ano, max_current, home_current, velocity, pwm_limit]
            properties:
              kt: {type: number, exclusiveMinimum: 0, description: "N m/A"}
              ano:
                description: current (A) to ANO code, piecewise linear (checked by rest2rest.trials.protocol.CurrentMap)
                type: object
                additionalProperties: false
                required: [amps, codes, zero]
                properties:
                  amps: {type: array, minItems: 2, items: {type: number, minimum: 0}, description: "A, increasing"}
                  codes: {type: array, minItems: 2, items: {type: number, minimum: 0}, description: "ANO codes, increasing"}
                  zero: {type: integer, minimum: 0, description: "ANO code of zero current"}
              max_current: {type: number, exclusiveMinimum: 0, description: "A"}
              home_current: {type: number, exclusiveMinimum: 0, description: "A, homing move"}
              velocity: {type: integer, minimum: 1, description: "rpm"}
              pwm_limit: {type: integer, minimum: 0}
  robustness:
    description: the sensitivity stage (bounds checked at load by rest2rest.checks)
    type: object
    additionalProperties: false
    required: [parameters, span, points, settle, map, tolerance]
    properties:
      parameters: {type: array, minItems: 1, uniqueItems: true, items: {type: string}, description: "plant parameters of the curves"}
      span: {type: number, description: "largest relative error, in (0, 1)"}
      points: {type: integer, description: "grid points, odd, >= 3"}
      settle: {type: number, description: "s simulated after each profile"}
      map:
        type: object
        additionalProperties: false
        required: [parameters, variants]
        properties:
          parameters: {type: array, minItems: 2, maxItems: 2, items: {type: string}, description: "the map's two parameters"}
          variants: {type: array, minItems: 1, uniqueItems: true, items: {type: string}, description: "the designs mapped (among design.variants)"}
      tolerance:
        type: object
        additionalProperties: false
        required: [position_pct, energy]
        properties:
          position_pct: {type: number, description: "% of xf"}
          energy: {type: number, description: "J"}
  statistics:
    type: object
    additionalProperties: false
    required: [rest_band, bootstrap]
    properties:
      rest_band: {type: number, exclusiveMinimum: 0, maximum: 1, description: "rest band about the steady state, rad"}
      bootstrap:
        type: object
        additionalProperties: false
        required: [samples, seed]
        properties:
          samples: {type: integer, description: "bootstrap resamples; in [100, 10^6], checked by rest2rest.statistics"}
          seed: {type: integer, minimum: 0, description: "seed of the bootstrap draws"}
