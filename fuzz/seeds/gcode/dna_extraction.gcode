; labrun 0.1.0 G-code preview (dry run)
; protocol: DNA extraction, spin column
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
; step 1/84 [clear the lysate] added: home all axes, because the gantry's position is unknown until it homes (line 22)
G28 ; home all axes
G1 Z160 F3000 ; safe Z
G1 A0 F1800 ; end-effector vertical
; step 2/84 [clear the lysate] added: attach the gripper, because the gripper attaches by electromagnet before the first pick (line 22)
G1 Z160 F3000 ; safe Z
G1 X20 Y280 F9000 ; over the tool dock
G1 Z60 F3000 ; onto the tool
M42 P1 S1 ; magnet on
G4 P300 ; let the magnet take hold
G1 Z160 F3000 ; lift the tool
; step 3/84 [clear the lysate] added: detect buckets (expect all empty), because the rotor's angle has not been seen yet (line 22)
G1 Z160 F3000 ; safe Z
G1 X150 Y105 Z180 F9000 ; camera over the rotor axis, up to capture height
M400 ; wait for motion to stop
G4 P250 ; let vibrations die down
; the host captures a frame here and finds the buckets
; step 4/84 [clear the lysate] load lysate from rack.A1 into bucket 1 (line 22)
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
; step 5/84 [clear the lysate] load balance from rack.A2 into bucket 2 (line 23)
G1 Z160 F3000 ; safe Z
G1 X48 Y30 F9000 ; over rack.A2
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
; step 6/84 [clear the lysate] added: detect buckets (expect lysate in 1, balance in 2), because the camera confirms every load and unload before the rotor spins (line 24)
G1 Z160 F3000 ; safe Z
G1 X150 Y105 Z180 F9000 ; camera over the rotor axis, up to capture height
M400 ; wait for motion to stop
G4 P250 ; let vibrations die down
; the host captures a frame here and finds the buckets
; step 7/84 [clear the lysate] added: park clear of the rotor, because the gantry must be clear of the rotor before it spins (line 24)
G1 Z160 F3000 ; safe Z
G1 X280 Y20 F9000 ; park clear of the rotor
M400 ; wait for motion to stop
; step 8/84 [clear the lysate] spin 10000 rpm (6708 xg) for 2 min (line 24)
M400 ; the gantry is parked: wait for it to stop
M42 P0 S1 ; centrifuge on, 10000 rpm
G4 S124 ; spin up 4 s, then spin 2 min
M42 P0 S0 ; centrifuge off
G4 S12 ; let the rotor coast to a stop
; step 9/84 [clear the lysate] added: detect buckets (expect lysate in 1, balance in 2), because the rotor stops at an unpredictable angle after a spin (line 25)
G1 Z160 F3000 ; safe Z
G1 X150 Y105 Z180 F9000 ; camera over the rotor axis, up to capture height
M400 ; wait for motion to stop
G4 P250 ; let vibrations die down
; the host captures a frame here and finds the buckets
; step 10/84 [clear the lysate] unload lysate from bucket 1 to rack.A1 (line 25)
G1 Z160 F3000 ; safe Z
G1 X190 Y150 F9000 ; over bucket 1
M280 P0 S80 ; open gripper
G1 Z86 F3000 ; down to the tube
M280 P0 S20 ; close gripper
G4 P300 ; grip
G1 Z160 F3000 ; lift the tube out
G1 X30 Y30 F9000 ; over rack.A1
G1 Z56 F3000 ; into the slot
M280 P0 S80 ; open gripper
G4 P300 ; release
G1 Z160 F3000 ; clear of the rack
; step 11/84 [clear the lysate] unload balance from bucket 2 to rack.A2 (line 26)
G1 Z160 F3000 ; safe Z
G1 X110 Y150 F9000 ; over bucket 2
M280 P0 S80 ; open gripper
G1 Z86 F3000 ; down to the tube
M280 P0 S20 ; close gripper
G4 P300 ; grip
G1 Z160 F3000 ; lift the tube out
G1 X48 Y30 F9000 ; over rack.A2
G1 Z56 F3000 ; into the slot
M280 P0 S80 ; open gripper
G4 P300 ; release
G1 Z160 F3000 ; clear of the rack
; step 12/84 [bind] pause: Mix the cleared supernatant with 600 uL binding buffer. Load 600 uL onto a spin column, put it in rack.B1, and... (line 30)
M400 ; finish motion
M291 P"Mix the cleared supernatant with 600 uL binding buffer. Load 600 uL onto a spin column, put it in rack.B1, and set the balance to 600 uL." R"labrun: operator" S2 ; wait for the operator
; step 13/84 [bind] operator places column at rack.B1 (line 31)
; operator: column is now at rack.B1
; step 14/84 [bind] operator fills column to 600 uL (line 32)
; operator: column now holds 600 uL
; step 15/84 [bind] added: detect buckets (expect all empty), because the operator may have turned the rotor during the pause (line 33)
G1 Z160 F3000 ; safe Z
G1 X150 Y105 Z180 F9000 ; camera over the rotor axis, up to capture height
M400 ; wait for motion to stop
G4 P250 ; let vibrations die down
; the host captures a frame here and finds the buckets
; step 16/84 [bind] load column from rack.B1 into bucket 1 (line 33)
G1 Z160 F3000 ; safe Z
G1 X30 Y48 F9000 ; over rack.B1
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
; step 17/84 [bind] load balance from rack.A2 into bucket 2 (line 34)
G1 Z160 F3000 ; safe Z
G1 X48 Y30 F9000 ; over rack.A2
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
; step 18/84 [bind] added: detect buckets (expect column in 1, balance in 2), because the camera confirms every load and unload before the rotor spins (line 35)
G1 Z160 F3000 ; safe Z
G1 X150 Y105 Z180 F9000 ; camera over the rotor axis, up to capture height
M400 ; wait for motion to stop
G4 P250 ; let vibrations die down
; the host captures a frame here and finds the buckets
; step 19/84 [bind] added: park clear of the rotor, because the gantry must be clear of the rotor before it spins (line 35)
G1 Z160 F3000 ; safe Z
G1 X280 Y20 F9000 ; park clear of the rotor
M400 ; wait for motion to stop
; step 20/84 [bind] spin 10000 rpm (6708 xg) for 60 s (line 35)
M400 ; the gantry is parked: wait for it to stop
M42 P0 S1 ; centrifuge on, 10000 rpm
G4 S64 ; spin up 4 s, then spin 60 s
M42 P0 S0 ; centrifuge off
G4 S12 ; let the rotor coast to a stop
; step 21/84 [bind] added: detect buckets (expect column in 1, balance in 2), because the rotor stops at an unpredictable angle after a spin (line 36)
G1 Z160 F3000 ; safe Z
G1 X150 Y105 Z180 F9000 ; camera over the rotor axis, up to capture height
M400 ; wait for motion to stop
G4 P250 ; let vibrations die down
; the host captures a frame here and finds the buckets
; step 22/84 [bind] unload column from bucket 1 to rack.B1 (line 36)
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
; step 23/84 [bind] unload balance from bucket 2 to rack.A2 (line 37)
G1 Z160 F3000 ; safe Z
G1 X110 Y150 F9000 ; over bucket 2
M280 P0 S80 ; open gripper
G1 Z86 F3000 ; down to the tube
M280 P0 S20 ; close gripper
G4 P300 ; grip
G1 Z160 F3000 ; lift the tube out
G1 X48 Y30 F9000 ; over rack.A2
G1 Z56 F3000 ; into the slot
M280 P0 S80 ; open gripper
G4 P300 ; release
G1 Z160 F3000 ; clear of the rack
; step 24/84 [bind the rest] pause: Discard the flow-through. Load the remaining 600 uL of the mix onto the column. (line 41)
M400 ; finish motion
M291 P"Discard the flow-through. Load the remaining 600 uL of the mix onto the column." R"labrun: operator" S2 ; wait for the operator
; step 25/84 [bind the rest] operator fills column to 600 uL (line 42)
; operator: column now holds 600 uL
; step 26/84 [bind the rest] added: detect buckets (expect all empty), because the operator may have turned the rotor during the pause (line 43)
G1 Z160 F3000 ; safe Z
G1 X150 Y105 Z180 F9000 ; camera over the rotor axis, up to capture height
M400 ; wait for motion to stop
G4 P250 ; let vibrations die down
; the host captures a frame here and finds the buckets
; step 27/84 [bind the rest] load column from rack.B1 into bucket 1 (line 43)
G1 Z160 F3000 ; safe Z
G1 X30 Y48 F9000 ; over rack.B1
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
; step 28/84 [bind the rest] load balance from rack.A2 into bucket 2 (line 44)
G1 Z160 F3000 ; safe Z
G1 X48 Y30 F9000 ; over rack.A2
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
; step 29/84 [bind the rest] added: detect buckets (expect column in 1, balance in 2), because the camera confirms every load and unload before the rotor spins (line 45)
G1 Z160 F3000 ; safe Z
G1 X150 Y105 Z180 F9000 ; camera over the rotor axis, up to capture height
M400 ; wait for motion to stop
G4 P250 ; let vibrations die down
; the host captures a frame here and finds the buckets
; step 30/84 [bind the rest] added: park clear of the rotor, because the gantry must be clear of the rotor before it spins (line 45)
G1 Z160 F3000 ; safe Z
G1 X280 Y20 F9000 ; park clear of the rotor
M400 ; wait for motion to stop
; step 31/84 [bind the rest] spin 10000 rpm (6708 xg) for 60 s (line 45)
M400 ; the gantry is parked: wait for it to stop
M42 P0 S1 ; centrifuge on, 10000 rpm
G4 S64 ; spin up 4 s, then spin 60 s
M42 P0 S0 ; centrifuge off
G4 S12 ; let the rotor coast to a stop
; step 32/84 [bind the rest] added: detect buckets (expect column in 1, balance in 2), because the rotor stops at an unpredictable angle after a spin (line 46)
G1 Z160 F3000 ; safe Z
G1 X150 Y105 Z180 F9000 ; camera over the rotor axis, up to capture height
M400 ; wait for motion to stop
G4 P250 ; let vibrations die down
; the host captures a frame here and finds the buckets
; step 33/84 [bind the rest] unload column from bucket 1 to rack.B1 (line 46)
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
; step 34/84 [bind the rest] unload balance from bucket 2 to rack.A2 (line 47)
G1 Z160 F3000 ; safe Z
G1 X110 Y150 F9000 ; over bucket 2
M280 P0 S80 ; open gripper
G1 Z86 F3000 ; down to the tube
M280 P0 S20 ; close gripper
G4 P300 ; grip
G1 Z160 F3000 ; lift the tube out
G1 X48 Y30 F9000 ; over rack.A2
G1 Z56 F3000 ; into the slot
M280 P0 S80 ; open gripper
G4 P300 ; release
G1 Z160 F3000 ; clear of the rack
; step 35/84 [wash 1] pause: Discard the flow-through. Add 500 uL wash buffer 1 to the column. Set the balance to 500 uL. (line 51)
M400 ; finish motion
M291 P"Discard the flow-through. Add 500 uL wash buffer 1 to the column. Set the balance to 500 uL." R"labrun: operator" S2 ; wait for the operator
; step 36/84 [wash 1] operator fills column to 500 uL (line 52)
; operator: column now holds 500 uL
; step 37/84 [wash 1] operator fills balance to 500 uL (line 53)
; operator: balance now holds 500 uL
; step 38/84 [wash 1] added: detect buckets (expect all empty), because the operator may have turned the rotor during the pause (line 54)
G1 Z160 F3000 ; safe Z
G1 X150 Y105 Z180 F9000 ; camera over the rotor axis, up to capture height
M400 ; wait for motion to stop
G4 P250 ; let vibrations die down
; the host captures a frame here and finds the buckets
; step 39/84 [wash 1] load column from rack.B1 into bucket 1 (line 54)
G1 Z160 F3000 ; safe Z
G1 X30 Y48 F9000 ; over rack.B1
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
; step 40/84 [wash 1] load balance from rack.A2 into bucket 2 (line 55)
G1 Z160 F3000 ; safe Z
G1 X48 Y30 F9000 ; over rack.A2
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
; step 41/84 [wash 1] added: detect buckets (expect column in 1, balance in 2), because the camera confirms every load and unload before the rotor spins (line 56)
G1 Z160 F3000 ; safe Z
G1 X150 Y105 Z180 F9000 ; camera over the rotor axis, up to capture height
M400 ; wait for motion to stop
G4 P250 ; let vibrations die down
; the host captures a frame here and finds the buckets
; step 42/84 [wash 1] added: park clear of the rotor, because the gantry must be clear of the rotor before it spins (line 56)
G1 Z160 F3000 ; safe Z
G1 X280 Y20 F9000 ; park clear of the rotor
M400 ; wait for motion to stop
; step 43/84 [wash 1] spin 10000 rpm (6708 xg) for 60 s (line 56)
M400 ; the gantry is parked: wait for it to stop
M42 P0 S1 ; centrifuge on, 10000 rpm
G4 S64 ; spin up 4 s, then spin 60 s
M42 P0 S0 ; centrifuge off
G4 S12 ; let the rotor coast to a stop
; step 44/84 [wash 1] added: detect buckets (expect column in 1, balance in 2), because the rotor stops at an unpredictable angle after a spin (line 57)
G1 Z160 F3000 ; safe Z
G1 X150 Y105 Z180 F9000 ; camera over the rotor axis, up to capture height
M400 ; wait for motion to stop
G4 P250 ; let vibrations die down
; the host captures a frame here and finds the buckets
; step 45/84 [wash 1] unload column from bucket 1 to rack.B1 (line 57)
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
; step 46/84 [wash 1] unload balance from bucket 2 to rack.A2 (line 58)
G1 Z160 F3000 ; safe Z
G1 X110 Y150 F9000 ; over bucket 2
M280 P0 S80 ; open gripper
G1 Z86 F3000 ; down to the tube
M280 P0 S20 ; close gripper
G4 P300 ; grip
G1 Z160 F3000 ; lift the tube out
G1 X48 Y30 F9000 ; over rack.A2
G1 Z56 F3000 ; into the slot
M280 P0 S80 ; open gripper
G4 P300 ; release
G1 Z160 F3000 ; clear of the rack
; step 47/84 [wash 2] pause: Discard the flow-through. Add 500 uL wash buffer 2 to the column. (line 62)
M400 ; finish motion
M291 P"Discard the flow-through. Add 500 uL wash buffer 2 to the column." R"labrun: operator" S2 ; wait for the operator
; step 48/84 [wash 2] operator fills column to 500 uL (line 63)
; operator: column now holds 500 uL
; step 49/84 [wash 2] added: detect buckets (expect all empty), because the operator may have turned the rotor during the pause (line 64)
G1 Z160 F3000 ; safe Z
G1 X150 Y105 Z180 F9000 ; camera over the rotor axis, up to capture height
M400 ; wait for motion to stop
G4 P250 ; let vibrations die down
; the host captures a frame here and finds the buckets
; step 50/84 [wash 2] load column from rack.B1 into bucket 1 (line 64)
G1 Z160 F3000 ; safe Z
G1 X30 Y48 F9000 ; over rack.B1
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
; step 51/84 [wash 2] load balance from rack.A2 into bucket 2 (line 65)
G1 Z160 F3000 ; safe Z
G1 X48 Y30 F9000 ; over rack.A2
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
; step 52/84 [wash 2] added: detect buckets (expect column in 1, balance in 2), because the camera confirms every load and unload before the rotor spins (line 66)
G1 Z160 F3000 ; safe Z
G1 X150 Y105 Z180 F9000 ; camera over the rotor axis, up to capture height
M400 ; wait for motion to stop
G4 P250 ; let vibrations die down
; the host captures a frame here and finds the buckets
; step 53/84 [wash 2] added: park clear of the rotor, because the gantry must be clear of the rotor before it spins (line 66)
G1 Z160 F3000 ; safe Z
G1 X280 Y20 F9000 ; park clear of the rotor
M400 ; wait for motion to stop
; step 54/84 [wash 2] spin 10000 rpm (6708 xg) for 3 min (line 66)
M400 ; the gantry is parked: wait for it to stop
M42 P0 S1 ; centrifuge on, 10000 rpm
G4 S184 ; spin up 4 s, then spin 3 min
M42 P0 S0 ; centrifuge off
G4 S12 ; let the rotor coast to a stop
; step 55/84 [wash 2] added: detect buckets (expect column in 1, balance in 2), because the rotor stops at an unpredictable angle after a spin (line 67)
G1 Z160 F3000 ; safe Z
G1 X150 Y105 Z180 F9000 ; camera over the rotor axis, up to capture height
M400 ; wait for motion to stop
G4 P250 ; let vibrations die down
; the host captures a frame here and finds the buckets
; step 56/84 [wash 2] unload column from bucket 1 to rack.B1 (line 67)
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
; step 57/84 [wash 2] unload balance from bucket 2 to rack.A2 (line 68)
G1 Z160 F3000 ; safe Z
G1 X110 Y150 F9000 ; over bucket 2
M280 P0 S80 ; open gripper
G1 Z86 F3000 ; down to the tube
M280 P0 S20 ; close gripper
G4 P300 ; grip
G1 Z160 F3000 ; lift the tube out
G1 X48 Y30 F9000 ; over rack.A2
G1 Z56 F3000 ; into the slot
M280 P0 S80 ; open gripper
G4 P300 ; release
G1 Z160 F3000 ; clear of the rack
; step 58/84 [dry the membrane] pause: Discard the flow-through and put the column back in its collection tube. Empty the balance tube. (line 72)
M400 ; finish motion
M291 P"Discard the flow-through and put the column back in its collection tube. Empty the balance tube." R"labrun: operator" S2 ; wait for the operator
; step 59/84 [dry the membrane] operator fills column to 0 uL (line 73)
; operator: column now holds 0 uL
; step 60/84 [dry the membrane] operator fills balance to 0 uL (line 74)
; operator: balance now holds 0 uL
; step 61/84 [dry the membrane] added: detect buckets (expect all empty), because the operator may have turned the rotor during the pause (line 75)
G1 Z160 F3000 ; safe Z
G1 X150 Y105 Z180 F9000 ; camera over the rotor axis, up to capture height
M400 ; wait for motion to stop
G4 P250 ; let vibrations die down
; the host captures a frame here and finds the buckets
; step 62/84 [dry the membrane] load column from rack.B1 into bucket 1 (line 75)
G1 Z160 F3000 ; safe Z
G1 X30 Y48 F9000 ; over rack.B1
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
; step 63/84 [dry the membrane] load balance from rack.A2 into bucket 2 (line 76)
G1 Z160 F3000 ; safe Z
G1 X48 Y30 F9000 ; over rack.A2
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
; step 64/84 [dry the membrane] added: detect buckets (expect column in 1, balance in 2), because the camera confirms every load and unload before the rotor spins (line 77)
G1 Z160 F3000 ; safe Z
G1 X150 Y105 Z180 F9000 ; camera over the rotor axis, up to capture height
M400 ; wait for motion to stop
G4 P250 ; let vibrations die down
; the host captures a frame here and finds the buckets
; step 65/84 [dry the membrane] added: park clear of the rotor, because the gantry must be clear of the rotor before it spins (line 77)
G1 Z160 F3000 ; safe Z
G1 X280 Y20 F9000 ; park clear of the rotor
M400 ; wait for motion to stop
; step 66/84 [dry the membrane] spin 10000 rpm (6708 xg) for 2 min (line 77)
M400 ; the gantry is parked: wait for it to stop
M42 P0 S1 ; centrifuge on, 10000 rpm
G4 S124 ; spin up 4 s, then spin 2 min
M42 P0 S0 ; centrifuge off
G4 S12 ; let the rotor coast to a stop
; step 67/84 [dry the membrane] added: detect buckets (expect column in 1, balance in 2), because the rotor stops at an unpredictable angle after a spin (line 78)
G1 Z160 F3000 ; safe Z
G1 X150 Y105 Z180 F9000 ; camera over the rotor axis, up to capture height
M400 ; wait for motion to stop
G4 P250 ; let vibrations die down
; the host captures a frame here and finds the buckets
; step 68/84 [dry the membrane] unload column from bucket 1 to rack.B1 (line 78)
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
; step 69/84 [dry the membrane] unload balance from bucket 2 to rack.A2 (line 79)
G1 Z160 F3000 ; safe Z
G1 X110 Y150 F9000 ; over bucket 2
M280 P0 S80 ; open gripper
G1 Z86 F3000 ; down to the tube
M280 P0 S20 ; close gripper
G4 P300 ; grip
G1 Z160 F3000 ; lift the tube out
G1 X48 Y30 F9000 ; over rack.A2
G1 Z56 F3000 ; into the slot
M280 P0 S80 ; open gripper
G4 P300 ; release
G1 Z160 F3000 ; clear of the rack
; step 70/84 [elute] pause: Move the column into a fresh 1.5 mL tube. Add 100 uL elution buffer to the membrane. Put 100 uL water in the b... (line 83)
M400 ; finish motion
M291 P"Move the column into a fresh 1.5 mL tube. Add 100 uL elution buffer to the membrane. Put 100 uL water in the balance." R"labrun: operator" S2 ; wait for the operator
; step 71/84 [elute] operator fills column to 100 uL (line 84)
; operator: column now holds 100 uL
; step 72/84 [elute] operator fills balance to 100 uL (line 85)
; operator: balance now holds 100 uL
; step 73/84 [elute] added: detect buckets (expect all empty), because the operator may have turned the rotor during the pause (line 86)
G1 Z160 F3000 ; safe Z
G1 X150 Y105 Z180 F9000 ; camera over the rotor axis, up to capture height
M400 ; wait for motion to stop
G4 P250 ; let vibrations die down
; the host captures a frame here and finds the buckets
; step 74/84 [elute] load column from rack.B1 into bucket 1 (line 86)
G1 Z160 F3000 ; safe Z
G1 X30 Y48 F9000 ; over rack.B1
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
; step 75/84 [elute] load balance from rack.A2 into bucket 2 (line 87)
G1 Z160 F3000 ; safe Z
G1 X48 Y30 F9000 ; over rack.A2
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
; step 76/84 [elute] wait 60 s (line 88)
M400 ; finish motion
G4 S60 ; wait 60 s
; step 77/84 [elute] added: detect buckets (expect column in 1, balance in 2), because the camera confirms every load and unload before the rotor spins (line 89)
G1 Z160 F3000 ; safe Z
G1 X150 Y105 Z180 F9000 ; camera over the rotor axis, up to capture height
M400 ; wait for motion to stop
G4 P250 ; let vibrations die down
; the host captures a frame here and finds the buckets
; step 78/84 [elute] added: park clear of the rotor, because the gantry must be clear of the rotor before it spins (line 89)
G1 Z160 F3000 ; safe Z
G1 X280 Y20 F9000 ; park clear of the rotor
M400 ; wait for motion to stop
; step 79/84 [elute] spin 10000 rpm (6708 xg) for 60 s (line 89)
M400 ; the gantry is parked: wait for it to stop
M42 P0 S1 ; centrifuge on, 10000 rpm
G4 S64 ; spin up 4 s, then spin 60 s
M42 P0 S0 ; centrifuge off
G4 S12 ; let the rotor coast to a stop
; step 80/84 [elute] added: detect buckets (expect column in 1, balance in 2), because the rotor stops at an unpredictable angle after a spin (line 90)
G1 Z160 F3000 ; safe Z
G1 X150 Y105 Z180 F9000 ; camera over the rotor axis, up to capture height
M400 ; wait for motion to stop
G4 P250 ; let vibrations die down
; the host captures a frame here and finds the buckets
; step 81/84 [elute] unload column from bucket 1 to rack.B1 (line 90)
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
; step 82/84 [elute] unload balance from bucket 2 to rack.A2 (line 91)
G1 Z160 F3000 ; safe Z
G1 X110 Y150 F9000 ; over bucket 2
M280 P0 S80 ; open gripper
G1 Z86 F3000 ; down to the tube
M280 P0 S20 ; close gripper
G4 P300 ; grip
G1 Z160 F3000 ; lift the tube out
G1 X48 Y30 F9000 ; over rack.A2
G1 Z56 F3000 ; into the slot
M280 P0 S80 ; open gripper
G4 P300 ; release
G1 Z160 F3000 ; clear of the rack
; step 83/84 [finish] pause: Discard the column. The DNA is in the tube in rack.B1: cap it and store it at -20 C. (line 95)
M400 ; finish motion
M291 P"Discard the column. The DNA is in the tube in rack.B1: cap it and store it at -20 C." R"labrun: operator" S2 ; wait for the operator
; step 84/84 added: park clear of the rotor, because the run ends with the gantry clear of the centrifuge (line 97)
G1 Z160 F3000 ; safe Z
G1 X280 Y20 F9000 ; park clear of the rotor
M400 ; wait for motion to stop
; end of protocol
M400 ; wait for motion to finish
M42 P0 S0 ; centrifuge off
