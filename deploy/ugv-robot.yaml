# UGV agent on a robot (install as /etc/copa/ugv.yaml; see deploy/README.md).
# Same schema as configs/ugv.yaml (ugv_agent/config.py); only the differences from it are set
# here apart from the transport and the encoder board.
robot_id: ugv1                    # distinct per robot in a fleet
vehicle_config: vehicle.yaml      # this folder first, then the repo's configs/
publish_rate_hz: 50.0
encoder:
  kind: serial                    # the line protocol of ugv_agent/encoders.py
  port: /dev/ttyACM0              # udev rule recommended: /dev/copa-encoders
  baudrate: 115200
  counter_bits: 32
transport:
  fleet: default
  mode: peer                      # fleet via zenohd: mode client + fleet-client.json5
  listen: []                      # empty: taken from the json5 file
  connect: []
  zenoh_config_file: /etc/copa/zenoh/pair-ugv.json5
