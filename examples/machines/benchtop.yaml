# The reference bench: the published prototype (Logan, Undieh, Goli, arXiv 2408.01576).
# A Duet 2 Ethernet on RepRapFirmware 3 drives a Cartesian gantry that tends a miniPCR Gyro
# with a custom 2-bucket swing-out rotor. This file is also built into labrun as `benchtop`.
#
# Units: lengths mm, angles degrees, feed rates mm/min, accelerations mm/s², as named.
name: benchtop
description: Duet 2 gantry and a fixed-speed miniPCR Gyro with a 2-bucket swing-out rotor

gantry:
  axes:                       # soft limits
    x: {min: 0, max: 300}
    y: {min: 0, max: 300}
    z: {min: 0, max: 220}
    a: {min: -90, max: 90}    # end-effector rotation about X, degrees
  safe_z: 160                 # clears the centrifuge and racks with a tube in the gripper
  park: [280, 20]             # clear of the rotor while it spins
  # GT2 belts on X and Y; T8 lead screws with an 8 mm lead on Z (3000 mm/min is 375 rpm,
  # well inside a NEMA 17's torque curve). Set these to the board's M203 and M201.
  feed: {xy: 9000, z: 3000, a: 1800}
  accel: {xy: 2000, z: 500, a: 600}

ports:                        # RRF 3 on a Duet 2: M950 creates them, M42 / M280 drive them
  centrifuge_power: {port: 0, pin: "fan2"}       # relay in the Gyro's supply (FAN2 header)
  tool_magnet: {port: 1, pin: "e1heat"}          # electromagnet that holds the tool (E1 heater MOSFET)
  gripper_servo: {servo: 0, pin: "exp.heater3"}  # two-finger gripper (expansion header)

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
  # A spin is held as dwells of at most spin_slice_s (default 2 s), so that a stop switches
  # the centrifuge off within one; the board's daemon.g switches it off at the spin's end
  # should the host die (examples/duet/).
  # spin_slice_s: 2
  balance_tolerance_g: 0.1
  # The keep-out: a cylinder over the rotor axis, from the deck to the top of travel, that no
  # move may enter while the rotor turns, nor until the G-code has dwelt spin_down_s after
  # the off. Here the swung-out tubes' reach (swing_radius + hole_radius = 65.5) plus 20 mm
  # for the gripper's fingers and a held tube, which is the default when the field is left
  # out. At gantry.park the tool point and the camera must both lie outside it.
  keep_out_radius: 85.5
  # A mark on the rotor tells bucket 1 from bucket 2 where the tubes look alike (two red
  # tubes, or two with no colour): a round sticker or a drilled spot, its centre `radius`
  # mm from the axis at `angle_deg` from bucket 1 (a sticker on bucket 1's arm, here), its
  # own radius `size` mm, darker or lighter than the rotor. Vision reads it at every detect.
  # fiducial: {radius: 22, angle_deg: 0, size: 2.5, look: light}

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
  # The cap top of a seated tube, above the bucket opening: the camera sees it shifted away
  # from the image centre by parallax (at 250 mm, 4 mm moves it about 3.7 px at the buckets), and
  # vision shifts it back. A closed flip cap: about 4; a screw cap: 7 to 9.
  cap_rise_mm: 4
