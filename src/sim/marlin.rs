//! The Marlin dialect of the simulated board (`labrun sim serve --marlin`): the line-number
//! and checksum discipline of Marlin 2 over USB, in front of the same firmware model, so
//! that `labrun send` can be tested against a board that asks for resends. The checks are
//! the simulator's own, written from Marlin's `GCodeQueue::get_serial_commands`.

/// Marlin's line-number discipline (`GCodeQueue::get_serial_commands`): a numbered line
/// must carry a good checksum and the next number, or the board asks for the line it wants
/// with `Resend:`; `M110 N<k>` sets the last number.
#[derive(Debug, Default)]
pub struct Marlin {
    last: u64,
}

impl Marlin {
    /// The command to run, or the answer that refuses the line.
    pub fn check(&mut self, line: &str) -> Result<String, String> {
        let line = line.trim();
        let Some(rest) = line.strip_prefix('N') else {
            if let Some(k) = line
                .strip_prefix("M110 N")
                .and_then(|k| k.trim().parse().ok())
            {
                self.last = k;
            }
            return Ok(line.to_owned());
        };
        let resend = |last: u64, why: &str| {
            format!("Error:{why}, Last Line: {last}\nResend: {}\nok\n", last + 1)
        };
        let Some((body, sum)) = line.rsplit_once('*') else {
            return Err(resend(self.last, "No Checksum with line number"));
        };
        let good = sum.trim().parse::<u8>().ok() == Some(super::checksum(body));
        if !good {
            return Err(resend(self.last, "checksum mismatch"));
        }
        let digits = rest.bytes().take_while(u8::is_ascii_digit).count();
        let n: u64 = rest[..digits].parse().unwrap_or(0);
        let cmd = body[1 + digits..].trim();
        if let Some(k) = cmd.strip_prefix("M110").map(|r| r.trim()) {
            self.last = k
                .strip_prefix('N')
                .and_then(|k| k.parse().ok())
                .unwrap_or(n);
            return Ok("M110".to_owned());
        }
        if n != self.last + 1 {
            return Err(resend(self.last, "Line Number is not Last Line Number+1"));
        }
        self.last = n;
        Ok(cmd.to_owned())
    }

    /// The board's answer as Marlin words it: its own M115, `ok` after everything.
    pub fn reply(text: &str) -> String {
        if text.contains("FIRMWARE_NAME: RepRapFirmware") {
            return "FIRMWARE_NAME:Marlin 2.1.2 (labrun simulator) PROTOCOL_VERSION:1.0 MACHINE_TYPE:labrun\nok\n".to_owned();
        }
        text.to_owned()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbered_lines_need_the_next_number_and_a_good_checksum() {
        let mut m = Marlin::default();
        // "N1 G28" XORs to 18 ('N'^'1'^' '^'G'^'2'^'8'), worked by hand.
        assert_eq!(m.check("N1 G28*18").unwrap(), "G28");
        let e = m.check("N2 G28*1").unwrap_err();
        assert!(
            e.contains("checksum mismatch") && e.contains("Resend: 2"),
            "{e}"
        );
        let e = m.check("N3 G28*16").unwrap_err();
        assert!(e.contains("Resend: 2"), "{e}");
        assert!(m.check("N2 G28").unwrap_err().contains("No Checksum"));
        assert_eq!(m.check("M110 N7").unwrap(), "M110 N7");
        assert_eq!(m.last, 7);
        assert_eq!(m.check("G90").unwrap(), "G90");
    }
}
