# The paper's simulation through the CiA 402 driver over SocketCAN vcan0; the emulated drive is its
# own process.
#   terminal 1:  servostack drive configs/cia402_vcan.yaml --protocol cia402
#   terminal 2:  servostack run configs/cia402_vcan.yaml
# (vcan0: sudo modprobe vcan && sudo ip link add dev vcan0 type vcan && sudo ip link set up vcan0)
extends: paper_simulation.yaml
name: paper_simulation_cia402_vcan
driver:
  name: cia402
  options:
    interface: socketcan
    channel: vcan0
    bitrate: 1000000
    node_ids: [1, 2]
    emulated_drive: false         # the drive is `servostack drive configs/cia402_vcan.yaml --protocol cia402`
    heartbeat_ms: 50
    heartbeat_timeout_s: 0.5      # a separate process answers: allow for scheduling
    master_heartbeat_ms: 50
    master_timeout_ms: 500
    feedback_timeout_s: 0.02
    sdo_timeout_s: 0.5
    presence_timeout_s: 5.0
    velocity_every_syncs: 10
