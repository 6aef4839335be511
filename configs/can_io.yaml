# Every key of the can_io driver, in a complete runnable configuration: a PI loop on a
# Linux box with SocketCAN interface can0 and a CAN I/O module speaking configs/softplc.dbc.
# (The double-tank autotune on the same hardware: configs/deploy_socketcan_dbc.yaml; with a
# CANopen CiA 401 module: configs/deploy_socketcan_canopen.yaml.)
#
#   sudo ip link set can0 type can bitrate 500000
#   sudo ip link set can0 up
#   softplc check configs/can_io.yaml       # validate without running
#   softplc run configs/can_io.yaml
#   candump can0 | python -m cantools decode configs/softplc.dbc      # (can-utils)
#
# The `bus:` mapping is passed to can.Bus(**bus) unchanged; other interfaces:
#   PCAN-USB:  {interface: pcan, channel: PCAN_USBBUS1, bitrate: 500000}
#   Kvaser:    {interface: kvaser, channel: 0, bitrate: 500000}
#   slcan:     {interface: slcan, channel: /dev/ttyACM0, bitrate: 500000}
#   several processes on one machine (no hardware): python -m can_remote -i virtual
#     -c softplc -H 127.0.0.1 -p 54701, then {interface: remote, channel: ws://127.0.0.1:54701/}
#   one process (tests, default): {interface: virtual, channel: softplc}
# Without can0 the run is loud: a WARNING at once, a summary at the end, exit code 4.
runtime:
  clock: realtime
  duration: 600.0
  handoff: none
image:
  - {name: y, type: REAL, direction: input, initial: 0.0}
  - {name: y2, type: REAL, direction: input, initial: 0.0}
  - {name: sensor_fault, type: BOOL, direction: input, initial: true}
  - {name: u, type: REAL, direction: output, initial: 0.0, safe: 0.0}
io:
  - type: can_io
    task: control             # optional, default the first task
    bus:
      interface: socketcan
      channel: can0
      bitrate: 500000
    dbc: softplc.dbc          # optional (default: the shipped DBC); relative to this file
    node_id: 1                # the I/O module: its IO_AI* frames carry NodeId 1
    plc_node_id: 0            # NodeId written into PLC_AO1 / TUNE_RESULT
    inputs:                   # timeout: s without a valid frame -> fault; range: plausible values
      - {var: y, message: IO_AI1, signal: PV, timeout: 0.3, range: [-10.0, 10.0]}
      - {var: y2, message: IO_AI2, signal: PV, timeout: 0.3}   # range: the DBC signal's
    outputs:
      - {var: u, message: PLC_AO1, signal: CV}               # sent every scan
    sensor_fault: sensor_fault  # BOOL in the image: stale input or bus lost; the value is held
    safe_on_fault: false      # true: send the outputs' declared safe values while faulted
    reconnect: {initial: 0.1, max: 5.0}   # s, exponential back-off when the bus is lost
    downloads:                # PARAM_DOWNLOAD frames from an engineering tool
      allowed_nodes: [2]      # others are counted (download_wrong_node) and ignored
      allow_mode: false       # a MODE request is refused unless true
      ranges: {K: [0.0, 100.0], Ti: [0.01, 10000.0], Td: [0.0, 1000.0], b: [0.0, 1.0]}
      image: {K: dl_K, Ti: dl_Ti, Td: dl_Td, b: dl_b, MODE: dl_mode, new: dl_new}
tasks:
  - name: control
    interval: 0.1
    priority: 0
    overrun: skip
    watchdog: {max_exec_s: 0.05, max_consecutive_overruns: 10}
    outputs: [u]
    programs:
      - {type: pid_loop, pv: y, out: u, sp: 0.5, kp: 0.6, ti: 7.1, umin: 0.0, umax: 10.0}
