; labrun 0.1.0 G-code preview (dry run)
; protocol: balance and spin
; machine: benchtop (miniPCR Gyro (custom swing-out rotor))
; no vision in a dry run: the rotor is taken to stand at 0 deg; a live run moves to the buckets vision finds
; every line is absolute: safe to send twice
G21 ; units: millimetres
G90 ; absolute positioning
M564 S1 H1 ; keep moves inside the axis limits, refuse moves before homing
M950 P0 C"fan2" ; centrifuge power
M950 P1 C"e1heat" ; tool electromagnet
M950 S0 C"exp.heater3" ; gripper servo
M42 P0 S0 ; centrifuge off
; step 1/16 [make a balance] added: home all axes, because the gantry's position is unknown until it homes (line 11)
G28 ; home all axes
G1 Z160 F3000 ; safe Z
G1 A0 F1800 ; end-effector vertical
; step 2/16 [make a balance] pause: Fill an empty tube with 450 uL water and put it in rack.D6. (line 11)
M400 ; finish motion
M291 P"Fill an empty tube with 450 uL water and put it in rack.D6." R"labrun: operator" S2 ; wait for the operator
; step 3/16 [make a balance] operator places balance at rack.D6 (line 12)
; operator: balance is now at rack.D6
; step 4/16 [make a balance] operator fills balance to 450 uL (line 13)
; operator: balance now holds 450 uL
; step 5/16 [spin] added: attach the gripper, because the gripper attaches by electromagnet before the first pick (line 17)
G1 Z160 F3000 ; safe Z
G1 X20 Y280 F9000 ; over the tool dock
G1 Z60 F3000 ; onto the tool
M42 P1 S1 ; magnet on
G4 P300 ; let the magnet take hold
G1 Z160 F3000 ; lift the tool
; step 6/16 [spin] added: detect buckets (expect all empty), because the rotor's angle has not been seen yet (line 17)
G1 Z160 F3000 ; safe Z
G1 X150 Y105 Z180 F9000 ; camera over the rotor axis, up to capture height
M400 ; wait for motion to stop
G4 P250 ; let vibrations die down
; the host captures a frame here and finds the buckets
; step 7/16 [spin] load sample from rack.A1 into bucket 1 (line 17)
G1 Z160 F3000 ; safe Z
G1 X30 Y30 F9000 ; over rack.A1
M280 P0 S80 ; open gripper
G1 Z48 F3000 ; down to the tube
M280 P0 S20 ; close gripper
G4 P300 ; grip
G1 Z160 F3000 ; lift the tube
G1 X190 Y150 F9000 ; over bucket 1
G1 Z95 F3000 ; into the bucket
M280 P0 S80 ; open gripper
G4 P300 ; release
G1 Z160 F3000 ; clear of the bucket
; step 8/16 [spin] load balance from rack.D6 into bucket 2 (line 18)
G1 Z160 F3000 ; safe Z
G1 X120 Y84 F9000 ; over rack.D6
M280 P0 S80 ; open gripper
G1 Z48 F3000 ; down to the tube
M280 P0 S20 ; close gripper
G4 P300 ; grip
G1 Z160 F3000 ; lift the tube
G1 X110 Y150 F9000 ; over bucket 2
G1 Z95 F3000 ; into the bucket
M280 P0 S80 ; open gripper
G4 P300 ; release
G1 Z160 F3000 ; clear of the bucket
; step 9/16 [spin] added: detect buckets (expect sample in 1, balance in 2), because the camera confirms every load and unload before the rotor spins (line 19)
G1 Z160 F3000 ; safe Z
G1 X150 Y105 Z180 F9000 ; camera over the rotor axis, up to capture height
M400 ; wait for motion to stop
G4 P250 ; let vibrations die down
; the host captures a frame here and finds the buckets
; step 10/16 [spin] added: park clear of the rotor, because the gantry must be clear of the rotor before it spins (line 19)
G1 Z160 F3000 ; safe Z
G1 X280 Y20 F9000 ; park clear of the rotor
M400 ; wait for motion to stop
; step 11/16 [spin] spin 10000 rpm (6708 xg) for 45 s (line 19)
M400 ; the gantry is parked: wait for it to stop
M42 P0 S1 ; centrifuge on, 10000 rpm
G4 S49 ; spin up 4 s, then spin 45 s
M42 P0 S0 ; centrifuge off
G4 S12 ; let the rotor coast to a stop
; step 12/16 [spin] added: detect buckets (expect sample in 1, balance in 2), because the rotor stops at an unpredictable angle after a spin (line 20)
G1 Z160 F3000 ; safe Z
G1 X150 Y105 Z180 F9000 ; camera over the rotor axis, up to capture height
M400 ; wait for motion to stop
G4 P250 ; let vibrations die down
; the host captures a frame here and finds the buckets
; step 13/16 [spin] unload sample from bucket 1 to rack.B1 (line 20)
G1 Z160 F3000 ; safe Z
G1 X190 Y150 F9000 ; over bucket 1
M280 P0 S80 ; open gripper
G1 Z86 F3000 ; down to the tube
M280 P0 S20 ; close gripper
G4 P300 ; grip
G1 Z160 F3000 ; lift the tube out
G1 X30 Y48 F9000 ; over rack.B1
G1 Z56 F3000 ; into the slot
M280 P0 S80 ; open gripper
G4 P300 ; release
G1 Z160 F3000 ; clear of the rack
; step 14/16 [spin] unload balance from bucket 2 to rack.D6 (line 21)
G1 Z160 F3000 ; safe Z
G1 X110 Y150 F9000 ; over bucket 2
M280 P0 S80 ; open gripper
G1 Z86 F3000 ; down to the tube
M280 P0 S20 ; close gripper
G4 P300 ; grip
G1 Z160 F3000 ; lift the tube out
G1 X120 Y84 F9000 ; over rack.D6
G1 Z56 F3000 ; into the slot
M280 P0 S80 ; open gripper
G4 P300 ; release
G1 Z160 F3000 ; clear of the rack
; step 15/16 added: detect buckets (expect all empty), because the camera confirms every load and unload before the run ends (line 23)
G1 Z160 F3000 ; safe Z
G1 X150 Y105 Z180 F9000 ; camera over the rotor axis, up to capture height
M400 ; wait for motion to stop
G4 P250 ; let vibrations die down
; the host captures a frame here and finds the buckets
; step 16/16 added: park clear of the rotor, because the run ends with the gantry clear of the centrifuge (line 23)
G1 Z160 F3000 ; safe Z
G1 X280 Y20 F9000 ; park clear of the rotor
M400 ; wait for motion to stop
; end of protocol
M400 ; wait for motion to finish
M42 P0 S0 ; centrifuge off
