//! The board's answers to the queries the host makes: M114 (where the axes are) and M409
//! (one value of the object model).

/// The user position from an M114 reply: `X:1.000 Y:2.000 Z:3.000 A:0.000 E:0.000 Count …`.
/// `None` unless X, Y and Z are all there; A is 0 when the board has no A axis.
pub fn parse_m114(text: &str) -> Option<[f64; 4]> {
    let mut at = [None; 4];
    for w in text.split_ascii_whitespace() {
        if w.starts_with("Count") {
            break;
        }
        let Some((k, v)) = w.split_once(':') else {
            continue;
        };
        let i = match k {
            "X" => 0,
            "Y" => 1,
            "Z" => 2,
            "A" => 3,
            _ => continue,
        };
        at[i] = v.parse::<f64>().ok().filter(|v| v.is_finite());
    }
    Some([at[0]?, at[1]?, at[2]?, at[3].unwrap_or(0.0)])
}

/// The number in an M409 reply's `result`.
pub fn parse_model_number(text: &str) -> Option<f64> {
    let v: serde_json::Value = serde_json::from_str(text.trim()).ok()?;
    v.get("result")?.as_f64()
}

/// The `result` of the M409 reply for `key` in `text`: the last line that is one. Over
/// HTTP a line's reply text may carry replies to earlier lines too (the board keeps its
/// reply buffer for a session that went away), so the reply is picked by its key.
pub fn m409_result(text: &str, key: &str) -> Option<serde_json::Value> {
    text.lines().rev().find_map(|l| {
        let mut v: serde_json::Value = serde_json::from_str(l.trim()).ok()?;
        (v.get("key")?.as_str()? == key)
            .then(|| v.get_mut("result").map(serde_json::Value::take))?
    })
}

/// The message box an M409 reply for `state.messageBox` shows: `Some(None)` when the
/// board shows none (`"result":null`), `Some(Some(seq))` when it shows the box numbered
/// `seq`, `None` when the reply says neither.
pub fn parse_message_box(text: &str) -> Option<Option<u64>> {
    match m409_result(text, "state.messageBox")? {
        serde_json::Value::Null => Some(None),
        b => b.get("seq")?.as_u64().map(Some),
    }
}

/// The value of output `port` in an M409 reply for `state.gpOut`: 0 for a port that is
/// not configured (`null`, or past the end of the array), `None` when the reply says
/// nothing.
pub fn parse_output(text: &str, port: u32) -> Option<f64> {
    let ports = m409_result(text, "state.gpOut")?;
    match ports.as_array()?.get(port as usize) {
        None | Some(serde_json::Value::Null) => Some(0.0),
        Some(p) => p.get("pwm")?.as_f64(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn m114_gives_the_user_position_not_the_counts() {
        assert_eq!(
            parse_m114("X:1.500 Y:2.000 Z:160.000 A:0.000 E:0.000 Count 1 2 3 4 Machine 9 9 9 9"),
            Some([1.5, 2.0, 160.0, 0.0])
        );
        assert_eq!(parse_m114("X:1 Y:2 Z:3"), Some([1.0, 2.0, 3.0, 0.0]));
        assert_eq!(parse_m114("X:1 Y:2 Count Z:3"), None);
        assert_eq!(parse_m114("X:NaN Y:2 Z:3"), None);
        assert_eq!(parse_m114("garbage"), None);
    }

    #[test]
    fn m409_gives_its_result_number() {
        assert_eq!(
            parse_model_number(r#"{"key":"state.upTime","flags":"","result":42}"#),
            Some(42.0)
        );
        assert_eq!(parse_model_number(r#"{"result":"idle"}"#), None);
        assert_eq!(parse_model_number("{"), None);
    }

    #[test]
    fn m409_gives_the_open_message_box() {
        assert_eq!(
            parse_message_box(r#"{"key":"state.messageBox","flags":"","result":null}"#),
            Some(None)
        );
        let k = r#""key":"state.messageBox","flags":"""#;
        assert_eq!(
            parse_message_box(&format!(r#"{{{k},"result":{{"mode":1,"seq":7}}}}"#)),
            Some(Some(7))
        );
        assert_eq!(
            parse_message_box(&format!(r#"{{{k},"result":{{"mode":1}}}}"#)),
            None
        );
        assert_eq!(parse_message_box(r#"{"result":null}"#), None, "no key");
        assert_eq!(parse_message_box(""), None);
    }

    #[test]
    fn m409_replies_are_picked_by_their_key() {
        // Replies to earlier lines may come first (a session that went away).
        let text = "{\"key\":\"move.axes[].homed\",\"flags\":\"\",\"result\":[true]}\nX:280.000 Y:20.000\n\n{\"key\":\"state.gpOut\",\"flags\":\"\",\"result\":[{\"pwm\":1},null]}\n";
        assert_eq!(parse_output(text, 0), Some(1.0));
        assert_eq!(parse_output(text, 1), Some(0.0), "not configured");
        assert_eq!(parse_output(text, 7), Some(0.0), "past the end");
        assert_eq!(
            parse_output("{\"key\":\"move.axes[].homed\",\"result\":[]}", 0),
            None
        );
        assert_eq!(parse_output("garbage", 0), None);
    }
}
