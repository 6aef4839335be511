# The double tank as a CAN I/O node: `softplc io-node configs/io_node_double_tank.yaml`
# (or `python -m plc_runtime.io.can.node ...`).  See plc_runtime/io/can/node.py for every key.
# With python-can-remote on loopback (plc_runtime.io.can.system starts it on a free port and
# passes --interface remote --channel ws://127.0.0.1:PORT/):
bus: {interface: remote, channel: "ws://127.0.0.1:54701/"}
node_id: 1              # NodeId in IO_AI1 (lower level, m) and IO_AI2 (upper level, m)
plc_node_id: 0          # only PLC_AO1 frames from this node are applied
plant:
  type: double_tank
  operating_level: 0.15 # m, lower tank; u0 follows from it
  noise_sigma: 0.001    # m, mm-level level-sensor noise
h: 0.05                 # plant step, s of plant time
send_period: 0.05       # sensor frame period, s of plant time
speedup: 1.0            # plant seconds per wall second (e.g. 10 for a faster-than-real-time run)
seed: 0
command_timeout: 0.5    # wall s without a valid PLC_AO1 -> on_timeout
on_timeout: safe        # safe: pump off (safe_u); hold: keep the last command
safe_u: 0.0             # V, pump off
