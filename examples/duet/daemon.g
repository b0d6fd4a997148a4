; sys/daemon.g for labrun's spin fallback (RepRapFirmware 3.3 or later).
;
; labrun holds a spin as short dwells, so that a stop can switch the centrifuge off at once.
; Before it switches the centrifuge on, it sets global.labrun_off_at to the uptime at which
; the spin ends (plus a margin). Should the host die mid-spin, this loop switches the
; centrifuge off at that time on its own, as a single long dwell would have.
;
; RRF runs daemon.g again 10 s after it ends, so it loops itself to look twice a second.
; Port 0 is the benchtop machine file's centrifuge_power port: use your machine's.
; Never put a blocking M291 here: it would stop the daemon until someone answers it.
while true
  if global.labrun_off_at > 0 && state.upTime >= global.labrun_off_at
    M42 P0 S0
    set global.labrun_off_at = 0
    echo "labrun: the host went quiet mid-spin; centrifuge switched off by daemon.g"
  G4 S0.5
