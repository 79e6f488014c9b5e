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
  board_rate_hz: 50.0             # the board's line rate: stamps come from its seq x 1/rate
  drift_ppm: 1000.0               # how far the board's oscillator may run slow of nominal
transport:
  fleet: default
  mode: peer                      # fleet via zenohd: mode client + fleet-client.json5
  listen: []                      # empty: taken from the json5 file (loopback there until you add the link's address)
  connect: []
  zenoh_config_file: /etc/copa/zenoh/pair-ugv.json5
  security:                       # TLS + mutual authentication + access control (common/security.py)
    enabled: true
    pki_dir: /etc/copa/pki        # ca.pem, acl.json, ugv-<robot_id>.pem/.key (0600) from `copa deploy certs`
    identity: null                # null: ugv/<robot_id>
    verify_name_on_connect: true
