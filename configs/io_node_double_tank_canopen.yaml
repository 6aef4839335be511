# The double tank as a CANopen CiA 401 I/O module (canopen LocalNode, shipped cia401_io.eds):
#   softplc io-node configs/io_node_double_tank_canopen.yaml
# (plc_runtime.io.can.system starts it with --interface remote --channel ws://127.0.0.1:PORT/
# next to a python-can-remote server).  See plc_runtime/io/canopen/slave.py for every key.
protocol: canopen
bus: {interface: remote, channel: "ws://127.0.0.1:54701/"}
node_id: 5
plant:
  type: double_tank
  operating_level: 0.15 # m, lower tank
  noise_sigma: 0.0005   # m (0.5 mm level-sensor noise, as configs/double_tank.yaml)
inputs:                 # 0x6401 channels: plant outputs, m <-> INTEGER16
  - {channel: 1, output: level_lower, scale: {raw: [-32767, 32767], eng: [-0.3, 0.3]}}
  - {channel: 2, output: level_upper, scale: {raw: [-32767, 32767], eng: [-0.3, 0.3]}}
outputs:                # 0x6411 channel 1: the pump voltage, V
  - {channel: 1, scale: {raw: [-32767, 32767], eng: [-25.0, 25.0]}}
h: 0.05                 # plant step, s of plant time
speedup: 1.0            # plant seconds per wall second (the runtime passes --speedup)
seed: 0
# Fail-safe: none here.  The master (the runtime's canopen_io driver) writes the consumer
# heartbeat 0x1016, the error behaviour 0x1029 and the pump's error value 0x6443/0x6444
# (its image safe value, 0 V) at commissioning; when the runtime's heartbeat stops, the
# module goes pre-operational and the pump off by itself.
