# The double-tank autotune over CAN, several processes on this machine:
#
#   softplc run configs/double_tank_can.yaml --out out/can
#
# The can_io driver starts a python-can-remote server on 127.0.0.1 (a free port) and the
# I/O node (softplc io-node configs/io_node_double_tank.yaml: the double tank in its own
# process, in real time x speedup, reading PLC_AO1 and sending IO_AI1/IO_AI2), then the
# runtime scans on the wall clock at the same speed-up. Every process is stopped at the end.
# On real hardware: replace `system:` by `bus: {interface: socketcan, channel: can0}`
# (see configs/can_io.yaml).
#
# The session is the one of configs/double_tank.yaml (same plant, setpoint, PI, design
# Rel2Ch0 with the statistical noise stop, validation step, classic baseline, units), with
# these differences, each for a reason:
#   - clock: real time x 20 instead of simulated time (the node is a real-time process);
#   - no load disturbance in the validation (the node has no load input) and no true
#     model (no sim_plant driver to take it from): no nu-gap in the report;
#   - level noise 1 mm at the node (io_node_double_tank.yaml) instead of 0.5 mm;
#   - sensor_fault from the driver (a lost or stale frame holds the PID, aborts the
#     experiment; the run then exits 4), pump initial 9.26 V (the node's operating point,
#     so the first frames do not kick the tank), 10 consecutive overruns allowed (the
#     shared wall clock) instead of 5.
runtime:
  clock: realtime
  speedup: 20.0             # task time runs 20× faster than the wall clock
  duration: 6000.0
  seed: 1
  handoff: process
image:
  - {name: level, type: REAL, direction: input, initial: 0.0}
  - {name: level_upper, type: REAL, direction: input, initial: 0.0}
  - {name: sensor_fault, type: BOOL, direction: input, initial: true}
  - {name: pump, type: REAL, direction: output, initial: 9.26, safe: 0.0}
io:
  - type: can_io
    system: {io_node: io_node_double_tank.yaml, speedup: 20.0}
    inputs:
      - {var: level, message: IO_AI1, signal: PV, timeout: 0.5}        # wall seconds
      - {var: level_upper, message: IO_AI2, signal: PV, timeout: 0.5}
    outputs:
      - {var: pump, message: PLC_AO1, signal: CV}
    sensor_fault: sensor_fault
tasks:
  - name: control
    interval: 0.1
    priority: 0
    overrun: skip
    watchdog: {max_exec_s: 0.05, max_consecutive_overruns: 10}
    outputs: [pump]
    programs:
      - type: autotune_session
        pv: level
        cv: pump
        sensor_fault: sensor_fault
        setpoint: 0.15
        pid: {K: 10.0, Ti: 50.0, u_min: 0.0, u_max: 22.0}
        autotune:
          design: Rel2Ch0
          relay_amplitude: 1.0
          gamma: 2.0
          noise_samples: 100
          noise_min: 30
          y_min: 0.02
          y_max: 0.28
          timeout: 1500.0
        apply: auto
        tuning: pi
        classic: true
        classic_rule: amigo
        validation: {step: 0.01, load: 0.0, window: 300.0, settle: 300.0}
        units: {pv: m, cv: V}
        true_model: null
