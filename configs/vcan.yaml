# The paper's simulation over SocketCAN vcan0: the simulated drive runs as its own process.
#   terminal 1:  servostack drive configs/vcan.yaml
#   terminal 2:  servostack run configs/vcan.yaml
# (vcan0: sudo modprobe vcan && sudo ip link add dev vcan0 type vcan && sudo ip link set up vcan0)
extends: paper_simulation.yaml
name: paper_simulation_can_vcan
driver:
  name: can
  options:
    interface: socketcan
    channel: vcan0
    bitrate: 1000000              # bus-load figure (vcan itself has no bit rate)
    node_ids: [1, 2]
    simulated_drive: false        # the drive is `servostack drive configs/vcan.yaml`
    feedback_timeout_s: 0.02      # a separate process answers: allow for scheduling
    missed_ticks_fault: 3         # 1 or 2 lost FEEDBACKs tolerated (predicted), the 3rd is DRIVE_TIMEOUT
    presence_timeout_s: 2.0
    watchdog_s: 0.05
    watchdog_max_s: 0.1
    drive_watchdog_s: 0.1
    send_retries: 3
