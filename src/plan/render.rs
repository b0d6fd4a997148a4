//! The plan as text, for `labrun plan`: one line per step, added steps marked with `+`.

use std::fmt::Write as _;

use super::Plan;
use crate::machine::{Machine, Speed};
use crate::units::trim;

impl Plan {
    pub fn render_text(&self, m: &Machine) -> String {
        let mut out = String::new();
        let speed = match m.centrifuge.speed {
            Speed::FixedRpm(r) => format!("fixed {} rpm", trim(r)),
            Speed::VariableRpm { min, max } => format!("{}..{} rpm", trim(min), trim(max)),
        };
        let _ = writeln!(
            out,
            "protocol \"{}\" on {} ({} buckets, {speed})",
            self.protocol.escape_debug(),
            // The machine file's own name, which no protocol check has seen.
            self.machine.escape_debug(),
            m.centrifuge.buckets
        );
        let _ = writeln!(out, "tubes:");
        let width = self.tubes.iter().map(|t| t.name.len()).max().unwrap_or(0);
        for t in &self.tubes {
            let start = t
                .start
                .as_ref()
                .map_or("off the bench".to_owned(), |s| s.to_string());
            let color = t.color.as_deref().unwrap_or("-");
            let _ = writeln!(
                out,
                "  {:width$}  {:>9}  {:7}  {start}",
                t.name,
                t.volume_ul.to_string(),
                color
            );
        }
        let added = self.steps.iter().filter(|s| s.is_added()).count();
        let _ = writeln!(
            out,
            "steps: {} ({} from the protocol, {added} added by the planner, marked +)",
            self.steps.len(),
            self.steps.len() - added
        );
        let num_w = self.steps.len().to_string().len();
        let mut last_block = None;
        for (i, s) in self.steps.iter().enumerate() {
            if s.block != last_block {
                if let Some(b) = s.block.and_then(|b| self.blocks.get(b)) {
                    let _ = writeln!(out, "  step \"{}\"", b.name.escape_debug());
                }
                last_block = s.block;
            }
            let mark = if s.is_added() { '+' } else { ' ' };
            let _ = write!(
                out,
                "  {mark} {:>num_w$}  {}  (line {})",
                i + 1,
                s.action,
                s.line
            );
            if let Some(reason) = s.added {
                let _ = write!(out, "  [added: {reason}]");
            }
            out.push('\n');
        }
        let _ = writeln!(out, "at the end:");
        for (name, place) in &self.final_locations {
            let _ = writeln!(out, "  {:width$}  {place}", name);
        }
        out
    }
}
