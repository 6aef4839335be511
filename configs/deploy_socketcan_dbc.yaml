# DEPLOYMENT: the double-tank autotune on real hardware, CAN I/O speaking the softplc DBC
# (configs/softplc.dbc: IO_AI1/IO_AI2 sensor frames in, PLC_AO1 actuator frame out, each
# with checksum, alive counter and node id).  Complete and runnable:
#
#   sudo ip link set can0 type can bitrate 500000 && sudo ip link set can0 up
#   softplc check configs/deploy_socketcan_dbc.yaml     # validate without running
#   softplc run configs/deploy_socketcan_dbc.yaml --out out/plant
#   candump can0 | python -m cantools decode configs/softplc.dbc      # watch the traffic
#
# What to change for another adapter (only the bus: mapping; it goes to can.Bus unchanged):
#   PCAN-USB:  bus: {interface: pcan, channel: PCAN_USBBUS1, bitrate: 500000}
#   Kvaser:    bus: {interface: kvaser, channel: 0, bitrate: 500000}
#   slcan:     bus: {interface: slcan, channel: /dev/ttyACM0, bitrate: 500000}
#   (SocketCAN sets the bitrate with `ip link`; the bitrate key below is then ignored.)
# Without the adapter (can0 absent) the run is loud: a WARNING at once, inputs stale ->
# sensor fault (PID holds, outputs safe), a summary at the end and exit code 4.
#
# Commissioning: set node_id to the I/O module's id, the timeouts to ~3 sensor periods,
# the PI's limits to the actuator's range, and the setpoint to the operating point.
runtime:
  clock: realtime           # the plant is real: one task second is one wall second
  duration: 7200.0          # s; the session stops earlier when it is done
  seed: 1
  handoff: process
  out: out/plant
image:
  - {name: level, type: REAL, direction: input, initial: 0.0}
  - {name: level_upper, type: REAL, direction: input, initial: 0.0}
  - {name: sensor_fault, type: BOOL, direction: input, initial: true}
  - {name: pump, type: REAL, direction: output, initial: 0.0, safe: 0.0}
io:
  - type: can_io
    bus: {interface: socketcan, channel: can0, bitrate: 500000}
    node_id: 1                # the I/O module's NodeId in its IO_AI* frames
    plc_node_id: 0            # our NodeId in PLC_AO1
    inputs:
      - {var: level, message: IO_AI1, signal: PV, timeout: 0.3, range: [-0.01, 0.40]}   # m
      - {var: level_upper, message: IO_AI2, signal: PV, timeout: 0.3, range: [-0.01, 0.40]}
    outputs:
      - {var: pump, message: PLC_AO1, signal: CV}          # V, sent every scan
    sensor_fault: sensor_fault
    safe_on_fault: true       # send the declared safe value (pump off) while faulted
    reconnect: {initial: 0.1, max: 5.0}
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
