"""The design stage: minimum-time LP pulse designs.

spec: variants, objectives and the design specification (light, no solver);
lp: the sparse LP, the min-time search and the design artefact's table;
condensed: the paper's condensed LP and plain bisection, the benchmark's baseline;
shaping: the baselines an engineer tries first (rigid, zv, zvd).
"""
