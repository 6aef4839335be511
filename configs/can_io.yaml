# CanIO driver on real hardware: a Linux box with SocketCAN interface can0.
#
#   sudo ip link set can0 type can bitrate 500000
#   sudo ip link set can0 up
#   candump can0            # (can-utils) to see the frames, decoded e.g. with cantools:
#   candump can0 | python -m cantools decode configs/softplc.dbc
#
# The `bus:` mapping is passed to can.Bus(**bus) unchanged; other interfaces:
#   PCAN-USB:  {interface: pcan, channel: PCAN_USBBUS1, bitrate: 500000}
#   Kvaser:    {interface: kvaser, channel: 0, bitrate: 500000}
#   slcan:     {interface: slcan, channel: /dev/ttyACM0, bitrate: 500000}
#   several processes on one machine (no hardware): python -m can_remote -i virtual
#     -c softplc -H 127.0.0.1 -p 54701, then {interface: remote, channel: ws://127.0.0.1:54701/}
#   one process (tests, default): {interface: virtual, channel: softplc}
#
# Use as the `params` of a driver entry of type can_io in a runtime configuration:
#   io:
#     - type: can_io
#       task: control       # optional, default the first task
#       <the keys below>
bus:
  interface: socketcan
  channel: can0
  bitrate: 500000
dbc: configs/softplc.dbc      # optional (this is the default); relative to the working directory
node_id: 1                    # the I/O module: its IO_AI* frames carry NodeId 1
plc_node_id: 0                # NodeId written into PLC_AO1 / TUNE_RESULT
inputs:
  - {var: y, message: IO_AI1, signal: PV, timeout: 0.3}    # s without a valid frame -> fault
  - {var: y2, message: IO_AI2, signal: PV, timeout: 0.3}
outputs:
  - {var: u, message: PLC_AO1, signal: CV}                 # sent every scan
sensor_fault: sensor_fault    # BOOL in the image: stale input or bus lost; the value is held
safe_on_fault: false          # true: send the outputs' declared safe values while faulted
reconnect: {initial: 0.1, max: 5.0}   # s, exponential back-off when the bus is lost
downloads:                    # PARAM_DOWNLOAD frames from an engineering tool
  allowed_nodes: [2]          # others are counted (download_wrong_node) and ignored
  allow_mode: false           # a MODE request is refused unless true
  ranges: {K: [0.0, 100.0], Ti: [0.01, 10000.0], Td: [0.0, 1000.0], b: [0.0, 1.0]}
  image: {K: dl_K, Ti: dl_Ti, Td: dl_Td, b: dl_b, MODE: dl_mode, new: dl_new}
