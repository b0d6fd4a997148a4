//! The command handlers: what each G- and M-code does to the board, and its reply.

use super::*;

/// What a handler answered: reply text (without `Error: `/`Warning: ` and `ok`).
pub(super) enum Outcome {
    Ok(String),
    Warning(String),
    Error(String),
    Reset,
}

pub(super) type Handled = Result<String, String>;

/// A pin name RRF would take: letters, digits, `.`, `_`, optionally after `!` and/or `^`.
pub(super) fn valid_pin(pin: &str) -> bool {
    let body = pin.trim_start_matches(['!', '^']);
    !body.is_empty()
        && body.len() <= 32
        && body
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'.' || b == b'_')
}

impl Firmware {
    pub(super) fn event(&mut self, at: f64, kind: EventKind) {
        self.events.push(Event {
            at,
            kind,
            commanded: self.user,
            actual: self.actual,
        });
    }

    pub(super) fn close_message_box(&mut self, cancelled: bool) {
        if let Some(mut b) = self.message_box.take() {
            b.closed_at = Some(self.now);
            b.cancelled = cancelled;
            let seq = b.seq;
            if let Some(m) = self.messages.iter_mut().rev().find(|m| m.seq == seq) {
                *m = b;
            }
            self.seq_state = self.seq_state.wrapping_add(1);
            self.event(self.now, EventKind::MessageClosed { seq, cancelled });
        }
    }

    // ----- commands -----

    pub(super) fn dispatch(&mut self, cmd: &Command) -> Outcome {
        let name = cmd.name();
        if self.halted
            && !matches!(
                name.as_str(),
                "M112" | "M999" | "M114" | "M115" | "M122" | "M409" | "M110"
            )
        {
            return Outcome::Error(format!(
                "{name}: the board is halted by an emergency stop; send M999 to reset it"
            ));
        }
        let handled: Handled = match (cmd.letter, cmd.number, cmd.fraction) {
            ('G', Some(0 | 1), None) => self.g1(cmd),
            ('G', Some(4), None) => self.g4(cmd),
            ('G', Some(20), None) => {
                self.inches = true;
                Ok(String::new())
            }
            ('G', Some(21), None) => {
                self.inches = false;
                Ok(String::new())
            }
            ('G', Some(28), None) => self.g28(cmd),
            ('G', Some(90), None) => {
                self.relative = false;
                Ok(String::new())
            }
            ('G', Some(91), None) => {
                self.relative = true;
                Ok(String::new())
            }
            ('M', Some(42), None) => self.m42(cmd),
            ('M', Some(110), None) => Ok(String::new()),
            ('M', Some(575), None) => self.m575(cmd),
            ('M', Some(112), None) => Ok(self.m112()),
            ('M', Some(114), None) => Ok(self.m114()),
            ('M', Some(115), None) => Ok(format!(
                "FIRMWARE_NAME: {FIRMWARE_NAME} FIRMWARE_VERSION: {FIRMWARE_VERSION} \
                 ELECTRONICS: {ELECTRONICS} FIRMWARE_DATE: {FIRMWARE_DATE}"
            )),
            ('M', Some(122), None) => Ok(self.m122()),
            ('M', Some(280), None) => self.m280(cmd),
            ('M', Some(291), None) => self.m291(cmd),
            ('M', Some(292), None) => self.m292(cmd),
            ('M', Some(400), None) => {
                self.wait_for_standstill();
                Ok(String::new())
            }
            ('M', Some(409), None) => self.m409(cmd),
            ('M', Some(564), None) => self.m564(cmd),
            ('M', Some(950), None) => self.m950(cmd),
            ('M', Some(999), None) => {
                self.m999();
                return Outcome::Reset;
            }
            ('T', _, _) => Err("Invalid tool number".to_owned()),
            _ => {
                let msg = format!("{name}: Command is not supported");
                return if self.cfg.strict_unknown {
                    Outcome::Error(msg)
                } else {
                    Outcome::Warning(msg)
                };
            }
        };
        match handled {
            Ok(t) => Outcome::Ok(t),
            Err(e) => Outcome::Error(format!("{name}: {e}")),
        }
    }

    pub(super) fn g1(&mut self, cmd: &Command) -> Handled {
        let scale = self.scale();
        let mut target = self.user;
        let mut mentioned = [false; 4];
        for (i, letter) in AXIS_LETTERS.iter().enumerate() {
            if let Some(v) = cmd.num(*letter)? {
                let v = v * scale;
                target[i] = if self.relative { self.user[i] + v } else { v };
                mentioned[i] = true;
            }
        }
        if let Some(f) = cmd.num('F')? {
            let f = f * scale;
            self.feed_rate = if f > MIN_FEED { f } else { MIN_FEED };
        }
        if !mentioned.contains(&true) {
            return Ok(String::new());
        }
        if self.no_moves_before_homing && (0..4).any(|i| mentioned[i] && !self.homed[i]) {
            return Err("insufficient axes homed".to_owned());
        }
        let outside = (0..4).any(|i| {
            !target[i].is_finite()
                || (self.limit_axes
                    && mentioned[i]
                    && self.homed[i]
                    && !self.limits[i].contains(target[i]))
        });
        if outside {
            return Err("target position outside machine limits".to_owned());
        }
        if target == self.user {
            return Ok(String::new()); // RRF drops a move that goes nowhere
        }
        let duration = self.move_time(&self.user, &target, self.feed_rate);
        self.wait_for_queue_space();
        let mut actual = self.actual;
        for i in 0..4 {
            if target[i] != self.user[i] {
                actual[i] = target[i] + self.noise(i);
            }
        }
        let start = self.motion_end();
        self.queue.push_back(Segment {
            start,
            end: start + duration,
            from_cmd: self.user,
            to_cmd: target,
            from_act: self.actual,
            to_act: actual,
        });
        self.user = target;
        self.actual = actual;
        self.queued_moves += 1;
        self.seq_move = self.seq_move.wrapping_add(1);
        Ok(String::new())
    }

    pub(super) fn g4(&mut self, cmd: &Command) -> Handled {
        let dwell = match cmd.num('S')? {
            Some(s) => s,
            None => match cmd.num('P')? {
                Some(p) => p.trunc() / 1000.0,
                None => 0.0,
            },
        };
        if dwell > MAX_DWELL_S {
            return Err("dwell too long".to_owned());
        }
        self.wait_for_standstill();
        if dwell > 0.0 {
            self.now += dwell;
            self.retire(self.now);
        }
        Ok(String::new())
    }

    pub(super) fn g28(&mut self, cmd: &Command) -> Handled {
        let mut axes: [bool; 4] = std::array::from_fn(|i| cmd.seen(AXIS_LETTERS[i]));
        if !axes.contains(&true) {
            axes = [true; 4];
        }
        self.wait_for_standstill();
        let mut t = [0.0; 4];
        for i in (0..4).filter(|&i| axes[i]) {
            let distance = self.done_act[i] - self.home[i];
            let speed = self.feed[i] / 60.0 * HOMING_SPEED_SHARE;
            t[i] = trapezoid_time(distance, speed, self.accel[i]) + HOMING_TOUCH_S;
            self.homed[i] = false;
        }
        self.now += t[0].max(t[1]) + t[2] + t[3];
        for i in (0..4).filter(|&i| axes[i]) {
            self.user[i] = self.home[i];
            self.actual[i] = self.home[i] + self.noise(i);
            self.homed[i] = true;
        }
        self.done_cmd = self.user;
        self.done_act = self.actual;
        self.seq_move = self.seq_move.wrapping_add(1);
        self.event(self.now, EventKind::Homed { axes });
        Ok(String::new())
    }

    pub(super) fn m42(&mut self, cmd: &Command) -> Handled {
        let port = cmd.must_uint('P', MAX_PORTS - 1)?;
        let s = cmd.must_num('S')?;
        let value = if (0.0..=1.0).contains(&s) {
            s
        } else if s > 1.0 && s <= 255.0 {
            s / 255.0
        } else {
            return Err("parameter 'S' out of range".to_owned());
        };
        let Some(p) = self.ports.get_mut(&port) else {
            return Err(format!("Output port {port} is not configured"));
        };
        p.value = value;
        let at = self.motion_end();
        self.seq_state = self.seq_state.wrapping_add(1);
        self.event(at, EventKind::Port { port, value });
        Ok(String::new())
    }

    pub(super) fn m280(&mut self, cmd: &Command) -> Handled {
        let servo = cmd.must_uint('P', MAX_SERVOS - 1)?;
        let s = cmd.num('S')?;
        let Some(sv) = self.servos.get_mut(&servo) else {
            return Err(format!("Invalid servo index {servo}"));
        };
        let Some(s) = s else {
            return Ok(match sv.degrees {
                Some(d) => format!("Servo {servo} is at {d:.1} degrees"),
                None => format!("Servo {servo} has not been set"),
            });
        };
        if s < 0.0 {
            return Err("parameter 'S' out of range".to_owned());
        }
        let degrees = if s < SERVO_MIN_US {
            s
        } else {
            (s - SERVO_MIN_US) / (SERVO_MAX_US - SERVO_MIN_US) * 180.0
        }
        .clamp(0.0, 180.0);
        sv.degrees = Some(degrees);
        let at = self.motion_end();
        self.event(at, EventKind::Servo { servo, degrees });
        Ok(String::new())
    }

    pub(super) fn m291(&mut self, cmd: &Command) -> Handled {
        let message = cmd
            .string('P')?
            .ok_or_else(|| "missing parameter 'P'".to_owned())?;
        let title = cmd.string('R')?.unwrap_or_default();
        let mode = cmd.uint('S', 7)?.unwrap_or(1);
        let timeout = cmd.num('T')?.unwrap_or(if mode <= 1 { 10.0 } else { 0.0 });
        if mode == 0 && timeout <= 0.0 {
            return Err("Attempt to create a message box that cannot be dismissed".to_owned());
        }
        if self.channel == Channel::Usb {
            // RepRap::SendAlert: no box, the text on the channel.
            if mode >= 2 {
                if self.stacked_waits >= MAX_STACK_DEPTH {
                    return Err("Push(): stack overflow on USB".to_owned());
                }
                self.stacked_waits += 1;
            }
            let mut lines = Vec::new();
            if !title.is_empty() {
                lines.push(format!("- {title} -"));
            }
            lines.push(message);
            match mode {
                2 => lines.push("Send M292 to continue".to_owned()),
                3 => lines.push("Send M292 to continue or M292 P1 to cancel".to_owned()),
                _ => {}
            }
            return Ok(lines.join("\n"));
        }
        let seq = self.next_msg_seq;
        self.next_msg_seq = self.next_msg_seq.wrapping_add(1);
        let b = MessageBox {
            seq,
            message,
            title,
            mode,
            // MessageBox::Create: only a box that can be dismissed times out.
            timeout: if mode <= 1 || mode == 3 { timeout } else { 0.0 },
            opened_at: self.now,
            closed_at: None,
            cancelled: false,
        };
        self.messages.push(b.clone());
        self.close_message_box(false);
        self.message_box = Some(b);
        self.seq_state = self.seq_state.wrapping_add(1);
        self.event(self.now, EventKind::MessageOpened { seq });
        Ok(String::new())
    }

    /// M292: closes the box shown if `S` is its number, or if there is no `S` (as
    /// `MessageBox::Acknowledge` does with 0); anything else is ignored, without an error.
    pub(super) fn m292(&mut self, cmd: &Command) -> Handled {
        let seq = cmd.uint('S', u32::MAX)?.unwrap_or(0);
        let cancelled = matches!(cmd.num('P'), Ok(Some(p)) if p == 1.0);
        if self
            .message_box
            .as_ref()
            .is_some_and(|b| seq == 0 || b.seq == seq)
        {
            self.close_message_box(cancelled);
        }
        Ok(String::new())
    }

    /// Closes the box shown once its timeout has run out.
    pub(super) fn time_out_message_box(&mut self) {
        if self
            .message_box
            .as_ref()
            .is_some_and(|b| b.timeout > 0.0 && self.now >= b.opened_at + b.timeout)
        {
            self.close_message_box(false);
        }
    }

    pub(super) fn m564(&mut self, cmd: &Command) -> Handled {
        if let Some(s) = cmd.num('S')? {
            self.limit_axes = s > 0.0;
        }
        if let Some(h) = cmd.num('H')? {
            self.no_moves_before_homing = h > 0.0;
        }
        self.seq_move = self.seq_move.wrapping_add(1);
        Ok(String::new())
    }

    pub(super) fn pin_taken(
        &self,
        pin: &str,
        except_port: Option<u32>,
        except_servo: Option<u32>,
    ) -> bool {
        let bare = |p: &str| p.trim_start_matches(['!', '^']).to_ascii_lowercase();
        let pin = bare(pin);
        self.ports
            .values()
            .any(|p| Some(p.port) != except_port && bare(&p.pin) == pin)
            || self
                .servos
                .values()
                .any(|s| Some(s.servo) != except_servo && bare(&s.pin) == pin)
    }

    pub(super) fn m950(&mut self, cmd: &Command) -> Handled {
        let pin = cmd.string('C')?;
        if let Some(pin) = &pin {
            if !pin.eq_ignore_ascii_case("nil") && !valid_pin(pin) {
                return Err(format!("Unknown pin name '{pin}'"));
            }
        }
        let freq = cmd.uint('Q', 65_535)?;
        if let Some(port) = cmd.uint('P', MAX_PORTS - 1)? {
            let Some(pin) = pin else {
                return match self.ports.get(&port) {
                    Some(p) => Ok(format!(
                        "Output port {port} is pin {}, frequency {}Hz",
                        p.pin,
                        p.pwm_hz.unwrap_or(500)
                    )),
                    None => Err(format!("Output port {port} is not configured")),
                };
            };
            if pin.eq_ignore_ascii_case("nil") {
                self.ports.remove(&port);
            } else if self.pin_taken(&pin, Some(port), None) {
                return Err(format!("Pin '{pin}' is not free"));
            } else {
                self.ports.insert(
                    port,
                    OutputPort {
                        port,
                        pin,
                        pwm_hz: freq,
                        value: 0.0,
                    },
                );
            }
        } else if let Some(servo) = cmd.uint('S', MAX_SERVOS - 1)? {
            let Some(pin) = pin else {
                return match self.servos.get(&servo) {
                    Some(s) => Ok(format!("Servo {servo} is pin {}", s.pin)),
                    None => Err(format!("Servo {servo} is not configured")),
                };
            };
            if pin.eq_ignore_ascii_case("nil") {
                self.servos.remove(&servo);
            } else if self.pin_taken(&pin, None, Some(servo)) {
                return Err(format!("Pin '{pin}' is not free"));
            } else {
                self.servos.insert(
                    servo,
                    Servo {
                        servo,
                        pin,
                        degrees: None,
                    },
                );
            }
        } else {
            return Err("missing parameter 'P'".to_owned());
        }
        self.seq_state = self.seq_state.wrapping_add(1);
        Ok(String::new())
    }

    pub(super) fn m112(&mut self) -> String {
        let (cmd, act) = self.position_at(self.now);
        self.queue.clear();
        self.user = cmd;
        self.actual = act;
        self.done_cmd = cmd;
        self.done_act = act;
        self.homed = [false; 4];
        self.halted = true;
        self.close_message_box(true);
        self.seq_state = self.seq_state.wrapping_add(1);
        self.event(self.now, EventKind::EmergencyStop);
        "Emergency Stop! Reset the controller to continue.".to_owned()
    }

    pub(super) fn m999(&mut self) {
        self.now += RESET_DELAY_S;
        let (_, act) = self.position_at(self.now);
        self.actual = act;
        self.done_act = act;
        self.power_on_state();
        self.boot_at = self.now;
        self.resets += 1;
        self.seq_state = self.seq_state.wrapping_add(1);
        self.event(self.now, EventKind::Reset);
    }

    /// M575 P0 S<bits>: on the USB channel, bit 0 makes a line number and checksum
    /// required (`GCodeBuffer::SetCommsProperties`); a line without them is then dropped in
    /// silence, as one with a wrong checksum is. B (baud) means nothing over USB.
    pub(super) fn m575(&mut self, cmd: &Command) -> Handled {
        let p = cmd.uint('P', 16)?.unwrap_or(0);
        if p != 0 {
            return Err(format!("M575: this board has no serial channel {p} to set"));
        }
        if let Some(bits) = cmd.uint('S', 255)? {
            self.checksum_required = bits & 1 == 1;
        }
        Ok(String::new())
    }

    pub(super) fn m114(&self) -> String {
        let (live, _) = self.position_at(self.now);
        let mut s = String::new();
        for (i, l) in AXIS_LETTERS.iter().enumerate() {
            let _ = write!(s, "{l}:{:.3} ", self.user[i]);
        }
        s.push_str("E:0.000 Count");
        for (i, v) in live.iter().enumerate() {
            let _ = write!(s, " {}", (v * self.cfg.steps_per_unit[i]).round() as i64);
        }
        s.push_str(" Machine");
        for v in &self.user {
            let _ = write!(s, " {v:.3}");
        }
        s.push_str(" Bed comp 0.000");
        s
    }

    pub(super) fn m122(&self) -> String {
        let up = (self.now - self.boot_at).max(0.0) as u64;
        let homed: String = (0..4)
            .map(|i| format!(" {}{}", AXIS_LETTERS[i], u8::from(self.homed[i])))
            .collect();
        format!(
            "=== Diagnostics ===\n\
             {FIRMWARE_NAME} version {FIRMWARE_VERSION} ({FIRMWARE_DATE}) running on {ELECTRONICS} (simulated by labrun)\n\
             Board ID: SIMULATED\n\
             Last reset {:02}:{:02}:{:02} ago, cause: {}\n\
             === Move ===\n\
             Moves queued {} of {}, completed {}, machine time {:.3} s\n\
             Axes homed:{homed}; status {}\n\
             === GCodes ===\n\
             USB lines executed {}, dropped for a bad checksum {}, refused as too long {}",
            up / 3600,
            up / 60 % 60,
            up % 60,
            if self.resets == 0 { "power up" } else { "software" },
            self.queue_len(),
            self.cfg.queue_moves.max(1),
            self.completed_moves,
            self.now,
            self.status(),
            self.executed.len(),
            self.dropped,
            self.too_long,
        )
    }
}
