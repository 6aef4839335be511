# The double-tank autotune over CAN, several processes on this machine:
#
#   softplc run configs/double_tank_can.yaml --out out/can
#
# The can_io driver starts a python-can-remote server on 127.0.0.1 (a free port) and the
# I/O node (softplc io-node configs/io_node_double_tank.yaml: the double tank in its own
# process, in real time × speedup, reading PLC_AO1 and sending IO_AI1/IO_AI2), then the
# runtime scans on the wall clock at the same speed-up. Every process is stopped at the end.
# On real hardware: replace `system:` by `bus: {interface: socketcan, channel: can0}`
# (see configs/can_io.yaml). The session is the one of configs/double_tank.yaml, without
# the load disturbance (the node has no load input) and without a true model.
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
          design: Rel2Ch2
          relay_amplitude: 1.0
          gamma: 2.0
          noise_samples: 100
          y_min: 0.02
          y_max: 0.28
          timeout: 1500.0
        apply: auto
        tuning: pi
        classic: true
        validation: {step: 0.01, load: 0.0, window: 300.0, settle: 300.0}
        true_model: null
