# The double-tank autotune over CANopen, several processes on this machine:
#
#   softplc run configs/double_tank_canopen.yaml --out out/canopen
#
# The canopen_io driver (the runtime as NMT master, node 127) starts a python-can-remote
# server on 127.0.0.1 and the tank as a CiA 401 module (softplc io-node
# configs/io_node_double_tank_canopen.yaml: a canopen LocalNode, node id 5), commissions it
# by SDO (identity checked against the EDS; heartbeat 0x1017; consumer heartbeat 0x1016 for
# the runtime, 350 ms; error behaviour 0x1029; the pump's error value 0x6443/0x6444 = its
# safe value 0 V; TPDO1 <- 0x6401:1,2, RPDO1 -> 0x6411:1, synchronous; all read back),
# starts it (NMT operational), and then every scan sends the pump voltage, SYNC (the module
# answers with its levels) and, every 100 ms, the runtime's own heartbeat.  The runtime
# stops (hang, crash, kill) -> its heartbeat stops -> the module turns the pump off by
# itself.  Module heartbeat lost -> sensor fault (PID holds, experiment aborts, one WARNING
# naming the node, exit 4); module restarted -> commissioned again.  At the end: NMT stop.
# On real hardware: configs/deploy_socketcan_canopen.yaml.
#
# The session is the one of configs/double_tank.yaml (same plant and level noise, setpoint,
# PI, design Rel2Ch0 with the statistical noise stop, validation step, classic baseline,
# units), with these differences, each for a reason:
#   - clock: real time x 20 instead of simulated time (the module is a real-time process);
#   - no load disturbance in the validation (the module has no load input) and no true
#     model (no sim_plant driver to take it from): no nu-gap in the report;
#   - sensor_fault from the driver, pump initial 9.26 V (the module's operating point), 10
#     consecutive overruns allowed (the shared wall clock) instead of 5.
runtime:
  clock: realtime
  speedup: 20.0             # task time runs 20x faster than the wall clock
  duration: 6000.0
  seed: 1
  handoff: process
image:
  - {name: level, type: REAL, direction: input, initial: 0.0}
  - {name: level_upper, type: REAL, direction: input, initial: 0.0}
  - {name: sensor_fault, type: BOOL, direction: input, initial: true}
  - {name: pump, type: REAL, direction: output, initial: 9.26, safe: 0.0}
io:
  - type: canopen_io
    system: {io_node: io_node_double_tank_canopen.yaml, speedup: 20.0}
    pdo: configure
    sync: true
    heartbeat: {producer_ms: 100, timeout: 0.35,     # the module's; timeout in wall s
                master_id: 127, master_ms: 100, consumer_ms: 350}   # the runtime's
    sensor_fault: sensor_fault
    nodes:
      - node_id: 5
        inputs:
          - {var: level, channel: 1, scale: {raw: [-32767, 32767], eng: [-0.3, 0.3]},
             timeout: 0.5, range: [-0.01, 0.3]}
          - {var: level_upper, channel: 2, scale: {raw: [-32767, 32767], eng: [-0.3, 0.3]},
             timeout: 0.5}
        outputs:
          - {var: pump, channel: 1, scale: {raw: [-32767, 32767], eng: [-25.0, 25.0]}}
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
