"""The trials stage: batches of one design run on the simulated rig or on the test bed.

batch: the trials artefact both backends write, the design profile a batch runs, batch checks;
spread: the trial-spread model of the simulated rig (seeded draws of true plants and clocks);
sim: the simulated batch (the sim backend);
protocol: the motion controller's command table, status bits, reply codec, ANO calibration and
per-tick wire time;
counter: the separate encoder counter's protocol;
rig: the rig backend, a package: settings (config, ANO calibration, bandwidth budget), link (the
serial links and their probe), loop (one trial's real-time loop and its faults), homing, journal,
run (the journalled batch under the watchdog), trials (that batch run and written as the trials
artefact);
watchdog: the trial loop in a child process whose parent turns the motor off if it dies, and back;
realtime: SCHED_FIFO and locked memory for the loop, where permitted;
emulator: an emulated controller, encoder counter and rig on a pty or TCP port, with fault injection.
"""
