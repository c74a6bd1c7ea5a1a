"""The trials stage: batches of one design run on the simulated rig or on the test bed.

batch: the trials artefact both backends write, the design profile a batch runs, batch checks;
spread: the trial-spread model of the simulated rig (seeded draws of true plants and clocks);
sim: the simulated batch (the sim backend);
protocol: the motion controller's command table, reply codec and per-tick bandwidth budget;
rig: the rig driver, its real-time trial loop, faults and the journalled batch (the rig backend);
emulator: an emulated controller and rig on a pty or TCP port, with fault injection.
"""
