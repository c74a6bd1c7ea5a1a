"""The identification stage: J1, J2, k, fc, fs, beta from encoder logs.

logs: reading and validating encoder logs (counts at this boundary only), writing CSV logs;
excitation: the excitation profiles and synthetic logs of them;
estimator: the estimator, its standard errors and the 'plant' artefact.
"""
