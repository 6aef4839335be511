# The double-tank autotune over CANopen, several processes on this machine:
#
#   softplc run configs/double_tank_canopen.yaml --out out/canopen
#
# The canopen_io driver (the runtime as NMT master) starts a python-can-remote server on
# 127.0.0.1 and the tank as a CiA 401 module (softplc io-node
# configs/io_node_double_tank_canopen.yaml: a canopen LocalNode, node id 5), commissions it
# by SDO (heartbeat 0x1017, TPDO1 <- 0x6401:1,2, RPDO1 -> 0x6411:1, synchronous), starts it
# (NMT operational), and then produces SYNC every scan: the module answers with its levels
# and applies the pump voltage.  Heartbeat lost -> sensor fault (PID holds, experiment
# aborts); module restarted -> commissioned again.  Same session as double_tank_can.yaml.
# On real hardware: configs/deploy_socketcan_canopen.yaml.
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
    heartbeat: {producer_ms: 100, timeout: 0.35}     # wall seconds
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
