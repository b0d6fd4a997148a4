//! Motion and queue timing: trapezoid moves, the move queue, where the arm really is.

use super::*;

/// One queued move.
#[derive(Debug, Clone)]
pub(super) struct Segment {
    pub(super) start: f64,
    pub(super) end: f64,
    pub(super) from_cmd: [f64; 4],
    pub(super) to_cmd: [f64; 4],
    pub(super) from_act: [f64; 4],
    pub(super) to_act: [f64; 4],
}

/// Time to travel `distance` from rest to rest with top speed `speed` (units/s) and
/// acceleration `accel` (units/s²): a trapezoid, or a triangle when the move is too short to
/// reach top speed (`distance < speed² / accel`).
pub fn trapezoid_time(distance: f64, speed: f64, accel: f64) -> f64 {
    let (d, v, a) = (distance.abs(), positive(speed), positive(accel));
    if !d.is_finite() || d == 0.0 {
        return 0.0;
    }
    if d >= v * v / a {
        d / v + v / a
    } else {
        2.0 * (d / a).sqrt()
    }
}

/// A usable positive rate: a machine built by hand (not through the loader) could hold 0 or NaN.
pub(super) fn positive(v: f64) -> f64 {
    if v.is_finite() && v > 1e-6 {
        v
    } else {
        1e-6
    }
}

pub(super) fn clamp_to(r: &Range, v: f64) -> f64 {
    if r.min.is_nan() || r.max.is_nan() || r.min > r.max {
        return v; // f64::clamp would panic
    }
    v.clamp(r.min, r.max)
}

pub(super) fn round3(v: f64) -> f64 {
    let r = (v * 1000.0).round() / 1000.0;
    if r.is_finite() {
        r
    } else {
        v
    }
}

impl Firmware {
    // ----- motion bookkeeping -----

    /// Retires the moves that have finished by `t`.
    pub(super) fn retire(&mut self, t: f64) {
        while let Some(s) = self.queue.front() {
            if s.end > t {
                break;
            }
            self.done_cmd = s.to_cmd;
            self.done_act = s.to_act;
            self.completed_moves += 1;
            self.queue.pop_front();
        }
    }

    pub(super) fn wait_for_standstill(&mut self) {
        self.now = self.motion_end();
        self.retire(self.now);
    }

    pub(super) fn wait_for_queue_space(&mut self) {
        self.retire(self.now);
        let cap = self.cfg.queue_moves.max(1);
        while self.queue.len() >= cap {
            let Some(first) = self.queue.front() else {
                break;
            };
            self.now = self.now.max(first.end);
            self.retire(self.now);
        }
    }

    pub(super) fn noise(&mut self, axis: usize) -> f64 {
        let sigma = self.cfg.noise_sigma[axis];
        if !(sigma.is_finite() && sigma > 0.0) {
            return 0.0;
        }
        let z: f64 = self.rng.sample(StandardNormal);
        z * sigma
    }

    /// Time of one rest-to-rest move at the requested feed (mm/min).
    pub(super) fn move_time(&self, from: &[f64; 4], to: &[f64; 4], feed: f64) -> f64 {
        let speed = |axis: usize| feed.min(self.feed[axis]) / 60.0;
        let xy = (to[0] - from[0]).hypot(to[1] - from[1]);
        let t_xy = trapezoid_time(xy, speed(0), self.accel[0]);
        let t_z = trapezoid_time(to[2] - from[2], speed(2), self.accel[2]);
        let t_a = trapezoid_time(to[3] - from[3], speed(3), self.accel[3]);
        t_xy.max(t_z).max(t_a)
    }

    pub(super) fn scale(&self) -> f64 {
        if self.inches {
            25.4
        } else {
            1.0
        }
    }
}
