# A larger bench: a 6-bucket swing-out rotor on a variable-speed centrifuge whose speed
# follows a PWM input, driven by a Duet 3 Mainboard 6HC (hence its out1..out9 pin names). It
# shows that nothing in labrun assumes two buckets, one speed or one board.
name: six_bucket
description: 400 mm gantry and a variable-speed 6-bucket centrifuge

gantry:
  axes:
    x: {min: 0, max: 400}
    y: {min: 0, max: 400}
    z: {min: 0, max: 250}
    a: {min: -90, max: 90}
  safe_z: 190
  park: [380, 380]
  feed: {xy: 9000, z: 1500, a: 1800}
  accel: {xy: 2000, z: 400, a: 600}

ports:
  centrifuge_power: {port: 2, pin: "out3", pwm_hz: 500}   # duty cycle sets the speed
  tool_magnet: {port: 1, pin: "out2"}
  gripper_servo: {servo: 0, pin: "exp.heater3"}

tool:
  dock: [20, 380, 70]
  gripper_open_deg: 85
  gripper_closed_deg: 25
  settle_ms: 300
  a_vertical_deg: 0

centrifuge:
  model: generic 6 × 2 mL swing-out microcentrifuge
  center: [250, 220]
  yaw_deg: 15
  buckets: 6
  bucket_radius: 55
  swing_radius: 84
  hole_radius: 5.5
  top_z: 95
  bucket_capacity_ul: 2000
  place_z: 110
  pick_z: 101
  speed: {variable_rpm: {min: 500, max: 13500}}
  spin_up_s: 8
  spin_down_s: 15
  balance_tolerance_g: 0.1
  # No move enters this cylinder over the rotor axis while the rotor turns or coasts:
  # swing_radius + hole_radius + 20 mm, the default (park, 206 mm out, is clear of it).
  keep_out_radius: 109.5

racks:
  - name: rack
    a1: [30, 30]
    pitch: [18, 18]
    rows: 4
    columns: 6
    pick_z: 48
    place_z: 56
  - name: cold
    a1: [30, 150]
    pitch: [20, 20]
    rows: 3
    columns: 4
    pick_z: 52
    place_z: 60

camera:
  resolution: [1280, 720]
  fx: 1100
  fy: 1100
  cx: 640
  cy: 360
  distortion: [0, 0, 0, 0, 0]
  offset: [0, 50, 150]
  capture_height: 260
  settle_ms: 250

vision:
  preset: default

tubes:
  empty_mass_g: 1.0
  density_g_per_ml: 1.0
  cap_rise_mm: 4
