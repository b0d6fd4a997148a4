# A broken machine file: `safe_zz` is a typo for `safe_z`. Used by ../machine_unknown_field.proto.
name: typo_field
description: the benchtop bench with a typo in a field name

gantry:
  axes:                       # soft limits
    x: {min: 0, max: 300}
    y: {min: 0, max: 300}
    z: {min: 0, max: 220}
    a: {min: -90, max: 90}    # end-effector rotation about X, degrees
  safe_zz: 160                 # clears the centrifuge and racks with a tube in the gripper
  park: [280, 20]             # clear of the rotor while it spins
  feed: {xy: 6000, z: 1200, a: 1800}
  accel: {xy: 1500, z: 300, a: 600}

ports:                        # RRF 3: M950 creates them, M42 / M280 drive them
  centrifuge_power: {port: 0, pin: "out1"}       # relay in the Gyro's supply
  tool_magnet: {port: 1, pin: "out2"}            # electromagnet that holds the tool
  gripper_servo: {servo: 0, pin: "exp.heater3"}  # two-finger gripper

tool:
  dock: [20, 280, 60]         # the gripper waits here; x, y, z of the magnet contact
  gripper_open_deg: 80
  gripper_closed_deg: 20
  settle_ms: 300
  a_vertical_deg: 0

centrifuge:
  model: miniPCR Gyro (custom swing-out rotor)
  center: [150, 150]          # rotor axis in the gantry frame
  yaw_deg: 0
  buckets: 2
  bucket_radius: 40           # bucket centres at rest, hanging vertically
  swing_radius: 60            # swung out: 6708 ×g at 10,000 rpm
  hole_radius: 5.5
  top_z: 80                   # bucket openings
  bucket_capacity_ul: 2000
  place_z: 95                 # release height: the tube tip is inside the bucket
  pick_z: 86                  # grasp height: the fingers close on the tube's cap collar
  speed: {fixed_rpm: 10000}
  spin_up_s: 4
  spin_down_s: 12
  balance_tolerance_g: 0.1

racks:
  - name: rack
    a1: [30, 30]              # centre of slot A1
    pitch: [18, 18]           # columns along x, rows along y
    rows: 4
    columns: 6
    pick_z: 48
    place_z: 56

camera:                       # Logitech C270 looking down
  resolution: [1280, 720]
  fx: 1420
  fy: 1420
  cx: 640
  cy: 360
  distortion: [0, 0, 0, 0, 0]
  offset: [0, 45, 150]        # lens relative to the tool point
  capture_height: 250         # lens above the bucket openings: about 0.18 mm per pixel
  settle_ms: 250

vision:
  preset: default             # or `paper`: the prototype's pipeline and parameters

tubes:
  empty_mass_g: 1.0           # a 1.5 mL microtube with its cap
  density_g_per_ml: 1.0
