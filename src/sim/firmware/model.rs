//! The object model (M409, `rr_model`) and the board's status.

use super::*;

/// Resolves an RRF object-model key: `a.b`, `a[2]`, `a[].b` (every element).
pub(crate) fn lookup(v: &Value, key: &str) -> Value {
    let parts: Vec<&str> = if key.is_empty() {
        Vec::new()
    } else {
        key.split('.').collect()
    };
    walk(v, &parts)
}

pub(super) fn walk(v: &Value, parts: &[&str]) -> Value {
    let Some((first, rest)) = parts.split_first() else {
        return v.clone();
    };
    let (name, index) = match first.find('[') {
        Some(i) => match first[i..]
            .strip_prefix('[')
            .and_then(|s| s.strip_suffix(']'))
        {
            Some(idx) => (&first[..i], Some(idx)),
            None => return Value::Null,
        },
        None => (*first, None),
    };
    let Some(field) = v.get(name) else {
        return Value::Null;
    };
    match index {
        None => walk(field, rest),
        Some("") => match field {
            Value::Array(items) => Value::Array(items.iter().map(|e| walk(e, rest)).collect()),
            _ => Value::Null,
        },
        Some(i) => match (field, i.parse::<usize>()) {
            (Value::Array(items), Ok(i)) => items.get(i).map_or(Value::Null, |e| walk(e, rest)),
            _ => Value::Null,
        },
    }
}

impl Firmware {
    pub(super) fn m409(&self, cmd: &Command) -> Handled {
        let key = cmd.string('K')?.unwrap_or_default();
        let flags = cmd.string('F')?.unwrap_or_default();
        let model = self.object_model();
        let (want_len, path) = match key.strip_prefix('#') {
            Some(p) => (true, p),
            None => (false, key.as_str()),
        };
        let mut result = lookup(&model, path);
        if want_len {
            result = match result {
                Value::Array(a) => json!(a.len()),
                _ => Value::Null,
            };
        }
        // In RRF's order (a JSON map here would sort it), ending in a newline of its own.
        Ok(format!(
            "{{\"key\":{},\"flags\":{},\"result\":{result}}}\n",
            Value::String(key),
            Value::String(flags)
        ))
    }

    pub(super) fn status(&self) -> &'static str {
        if self.halted {
            "halted"
        } else if self.motion_end() > self.now
            || self
                .message_box
                .as_ref()
                .is_some_and(MessageBox::is_blocking)
        {
            "busy"
        } else {
            "idle"
        }
    }

    /// The part of RRF's object model the simulator keeps, as M409 reports it.
    pub fn object_model(&self) -> Value {
        let (live, _) = self.position_at(self.now);
        let axes: Vec<Value> = (0..4)
            .map(|i| {
                json!({
                    "acceleration": round3(self.accel[i]),
                    "babystep": 0,
                    "drivers": [i.to_string()],
                    "homed": self.homed[i],
                    "letter": AXIS_LETTERS[i].to_string(),
                    "machinePosition": round3(live[i]),
                    "max": self.limits[i].max,
                    "min": self.limits[i].min,
                    "speed": round3(self.feed[i]),
                    "stepsPerMm": self.cfg.steps_per_unit[i],
                    "userPosition": round3(self.user[i]),
                    "visible": true,
                })
            })
            .collect();
        let top = self.ports.keys().next_back().map_or(0, |p| p + 1);
        let gp_out: Vec<Value> = (0..top)
            .map(|p| match self.ports.get(&p) {
                Some(o) => json!({"freq": o.pwm_hz.unwrap_or(500), "pwm": round3(o.value)}),
                None => Value::Null,
            })
            .collect();
        let message_box = match &self.message_box {
            Some(b) => json!({
                "axisControls": 0,
                "cancelButton": b.mode == 3,
                "message": b.message,
                "mode": b.mode,
                "seq": b.seq,
                "timeout": b.timeout,
                "title": b.title,
            }),
            None => Value::Null,
        };
        let up = (self.now - self.boot_at).max(0.0);
        json!({
            "boards": [{
                "firmwareDate": FIRMWARE_DATE,
                "firmwareName": FIRMWARE_NAME,
                "firmwareVersion": FIRMWARE_VERSION,
                "name": ELECTRONICS,
                "shortName": "2Ethernet",
            }],
            "move": {
                "axes": axes,
                "limitAxes": self.limit_axes,
                "noMovesBeforeHoming": self.no_moves_before_homing,
                "queue": [{"gcodeLength": self.queue_len(), "length": self.cfg.queue_moves.max(1)}],
            },
            "seqs": {
                "boards": 0,
                "directories": 0,
                "fans": 0,
                "global": 0,
                "heat": 0,
                "inputs": 0,
                "job": 0,
                "move": self.seq_move,
                "network": 0,
                "reply": self.seq_reply,
                "sensors": 0,
                "spindles": 0,
                "state": self.seq_state,
                "tools": 0,
                "volumes": 0,
            },
            "state": {
                "atxPower": Value::Null,
                "currentTool": -1,
                "gpOut": gp_out,
                "machineMode": "FFF",
                "messageBox": message_box,
                "msUpTime": ((up.fract() * 1000.0) as u64).min(999),
                "nextTool": -1,
                "previousTool": -1,
                "status": self.status(),
                "time": Value::Null,
                "upTime": up as u64,
            },
        })
    }
}
