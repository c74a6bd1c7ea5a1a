$schema: "https://json-schema.org/draft/2020-12/schema"
description: rest2rest workflow configuration (config/README.md explains every key)
type: object
additionalProperties: false
required: [plant, design]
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
  design:
    type: object
    additionalProperties: false
    required: [variants, dt, umax, xf, epsilon, objective, max_tf]
    properties:
      variants:
        type: array
        minItems: 1
        uniqueItems: true
        items: {enum: [nonrobust, robust]}
      dt: {type: number, exclusiveMinimum: 0, maximum: 1, description: "sample period, s"}
      umax: {type: number, exclusiveMinimum: 0, description: "largest motor torque, N m (> fs + epsilon)"}
      xf: {type: number, exclusiveMinimum: 0, description: "target rotation, rad"}
      epsilon: {type: number, exclusiveMinimum: 0, description: "constraint margin, N m and rad/s"}
      objective: {enum: [velocity_margin, spring_torque]}
      max_tf: {type: number, exclusiveMinimum: 0, description: "horizon cap, s"}
