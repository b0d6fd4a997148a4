//! The YAML front end. It reads the same protocol written as YAML into the same syntax tree
//! as the `.proto` front end, so both lower to the same plan. Quantities, locations and
//! bucket choices are strings in the language's own syntax (`600 uL`, `rack.A1`,
//! `bucket opposite lysate`) and are parsed by the same grammar rules.

use serde_yaml::{Mapping, Value};

use super::ast::*;
use super::proto::{self, parse_fragment};
use super::{chars, Rule, SyntaxCode, SyntaxError, MAX_DEPTH, MAX_STRING};
use crate::diag::did_you_mean;
use crate::span::{Span, Spanned};
use crate::yamlspan::{Seg, YamlIndex};

/// Parses a protocol written as YAML.
pub fn parse_yaml(text: &str) -> Result<Protocol, Vec<SyntaxError>> {
    let value: Value = serde_yaml::from_str(text).map_err(|e| vec![yaml_error(&e, text)])?;
    let mut w = Walker {
        idx: YamlIndex::new(text),
        text,
        path: Vec::new(),
        errors: Vec::new(),
        depth: 1,
    };
    let protocol = w.protocol(&value);
    match protocol {
        Some(p) if w.errors.is_empty() => Ok(p),
        _ => {
            if w.errors.is_empty() {
                w.errors.push(SyntaxError::new(
                    SyntaxCode::YamlValue,
                    Span::new(0, 0),
                    "the YAML is not a protocol",
                ));
            }
            Err(w.errors)
        }
    }
}

/// A serde_yaml error as a diagnostic at the place it names.
pub fn yaml_error(e: &serde_yaml::Error, text: &str) -> SyntaxError {
    let at = e.location().map(|l| l.index()).unwrap_or(0).min(text.len());
    let end = text[at..].find('\n').map(|n| at + n).unwrap_or(text.len());
    let msg = e.to_string();
    let msg = msg.split(" at line ").next().unwrap_or(&msg).to_owned();
    if msg.contains("recursion limit exceeded") {
        return too_deep(Span::new(at, end.max(at)));
    }
    // A tab where YAML wants indentation: the reader says only that the character "cannot
    // start any token", and a terminal shows the tab as spaces.
    let line_start = text[..at].rfind('\n').map_or(0, |i| i + 1);
    let indent_end = text[line_start..]
        .find(|c: char| c != ' ' && c != '\t')
        .map_or(text.len(), |i| line_start + i);
    let tab = text[line_start..indent_end.max(at).min(end.max(at))]
        .find('\t')
        .map(|i| line_start + i);
    if let Some(tab) = tab {
        return SyntaxError::new(
            SyntaxCode::Yaml,
            Span::new(tab, tab + 1),
            "the YAML is malformed: a tab in the indentation (YAML indents with spaces only)",
        )
        .label("a tab")
        .help("replace the tabs at the start of this line with spaces");
    }
    // `pause: Note: keep it on ice`: a second `: ` on the line, in what was meant as the
    // value. (A key indented too far, the same error, has one.)
    let line = &text[line_start..end.max(at)];
    let colons = line.split('#').next().unwrap_or("").matches(": ").count()
        + usize::from(line.trim_end().ends_with(':'));
    let help = if msg.contains("mapping values are not allowed") && colons >= 2 {
        "a value that holds `: ` must be quoted: `pause: \"Note: keep it on ice\"`"
    } else {
        "check the indentation and quoting on this line"
    };
    SyntaxError::new(
        SyntaxCode::Yaml,
        Span::new(at, end.max(at)),
        format!("the YAML is malformed: {msg}"),
    )
    .label("here")
    .help(help)
}

fn too_deep(span: Span) -> SyntaxError {
    SyntaxError::new(
        SyntaxCode::TooDeep,
        span,
        format!("blocks are nested more than {MAX_DEPTH} deep"),
    )
    .label("too deep")
    .help("flatten the nested `repeat` blocks: `repeat: 4` around `repeat: 5` is `repeat: 20`")
}

#[derive(Clone)]
enum P {
    Key(String),
    Index(usize),
}

struct Walker<'t> {
    idx: YamlIndex<'t>,
    text: &'t str,
    path: Vec<P>,
    errors: Vec<SyntaxError>,
    /// How many blocks enclose the current node (the protocol is the first).
    depth: usize,
}

const TOP_KEYS: &[&str] = &["protocol", "machine", "let", "tubes", "steps"];
const TUBE_KEYS: &[&str] = &["name", "volume", "at", "color", "colour"];
const ACTION_KEYS: &[&str] = &[
    "load", "unload", "spin", "wait", "pause", "fill", "place", "repeat",
];

impl<'t> Walker<'t> {
    fn segs(&self) -> Vec<Seg<'_>> {
        self.path
            .iter()
            .map(|p| match p {
                P::Key(k) => Seg::Key(k),
                P::Index(i) => Seg::Index(*i),
            })
            .collect()
    }

    fn here(&self) -> Span {
        self.idx.span(&self.segs())
    }

    fn value_here(&self) -> Span {
        self.idx.value_span(&self.segs())
    }

    /// Runs `f` one block deeper, refusing nesting beyond [`MAX_DEPTH`] as `.proto` does.
    fn nested<T>(&mut self, f: impl FnOnce(&mut Self) -> Option<T>) -> Option<T> {
        if self.depth >= MAX_DEPTH {
            let span = self.here();
            if !self.errors.iter().any(|e| e.code == SyntaxCode::TooDeep) {
                self.errors.push(too_deep(span));
            }
            return None;
        }
        self.depth += 1;
        let r = f(self);
        self.depth -= 1;
        r
    }

    fn with<T>(&mut self, p: P, f: impl FnOnce(&mut Self) -> T) -> T {
        self.path.push(p);
        let r = f(self);
        self.path.pop();
        r
    }

    fn key<T>(&mut self, k: &str, f: impl FnOnce(&mut Self) -> T) -> T {
        self.with(P::Key(k.to_owned()), f)
    }

    fn error(
        &mut self,
        code: SyntaxCode,
        span: Span,
        msg: impl Into<String>,
        label: &str,
        help: Option<String>,
    ) {
        let mut e = SyntaxError::new(code, span, msg).label(label);
        if let Some(h) = help {
            e = e.help(h);
        }
        self.errors.push(e);
    }

    fn wrong_type(&mut self, what: &str, v: &Value) {
        let span = self.value_here();
        let found = describe(v);
        self.error(
            SyntaxCode::YamlValue,
            span,
            format!("expected {what}, found {found}"),
            "here",
            None,
        );
    }

    /// A YAML number that is not finite (`.nan`, `.inf`, or too large for a float).
    fn not_finite(&mut self, n: &serde_yaml::Number) {
        let span = self.value_here();
        self.error(
            SyntaxCode::Number,
            span,
            format!("`{n}` is not a number labrun can use"),
            "not a finite number",
            Some("quantities are finite numbers with a unit, such as `30 s` or `600 uL`".into()),
        );
    }

    /// Refuses a key that only looks like a name (`vоlume`, with a Cyrillic `о`) or is not
    /// ASCII, pointing into the key where it is found from `span` on.
    fn key_chars(&mut self, name: &str, span: Span) -> bool {
        let Err(e) = chars::check_fragment(name, 0) else {
            return true;
        };
        let e = match self.text.get(span.start..).and_then(|t| t.find(name)) {
            Some(at) => e.shifted(span.start + at),
            None => SyntaxError { span, ..e },
        };
        self.errors.push(e);
        false
    }

    fn check_keys(&mut self, map: &Mapping, allowed: &[&str], context: &str) {
        for k in map.keys() {
            match k.as_str() {
                Some(name) if allowed.contains(&name) => {}
                Some(name) => {
                    let name = name.to_owned();
                    let span = self.key(&name, |w| w.here());
                    if !self.key_chars(&name, span) {
                        continue;
                    }
                    let help = did_you_mean(&name, allowed.iter().copied())
                        .unwrap_or_else(|| format!("{context} takes {}", allowed.join(", ")));
                    self.error(
                        SyntaxCode::YamlKey,
                        span,
                        format!("unknown key `{name}` in {context}"),
                        "not a key here",
                        Some(help),
                    );
                }
                None => {
                    let span = self.here();
                    self.error(
                        SyntaxCode::YamlKey,
                        span,
                        format!("keys in {context} must be names"),
                        "here",
                        None,
                    );
                }
            }
        }
    }

    fn protocol(&mut self, v: &Value) -> Option<Protocol> {
        let Some(map) = v.as_mapping() else {
            self.wrong_type("a mapping with `protocol`, `tubes` and `steps`", v);
            return None;
        };
        self.check_keys(map, TOP_KEYS, "a protocol");
        let name = self.key("protocol", |w| match map.get("protocol") {
            Some(v) => w.string(v),
            None => {
                w.error(
                    SyntaxCode::YamlValue,
                    Span::new(0, 0),
                    "the protocol has no `protocol:` name",
                    "here",
                    Some("start with `protocol: \"name\"`".into()),
                );
                None
            }
        })?;
        let mut items = Vec::new();
        if let Some(m) = map.get("machine") {
            if let Some(s) = self.key("machine", |w| w.string(m)) {
                items.push(Item::Machine(s));
            }
        }
        if let Some(lets) = map.get("let") {
            self.key("let", |w| w.lets(lets, &mut items));
        }
        if let Some(tubes) = map.get("tubes") {
            self.key("tubes", |w| w.tubes(tubes, &mut items));
        }
        if let Some(steps) = map.get("steps") {
            let body = self.key("steps", |w| w.step_items(steps));
            items.extend(body);
        }
        let span = Span::new(0, self.text.len());
        Some(Protocol { name, items, span })
    }

    /// A string value. A block scalar's final line break is dropped; any other line break
    /// or control character is refused, as in the language's strings.
    fn string(&mut self, v: &Value) -> Option<Spanned<String>> {
        let span = self.value_here();
        match v {
            Value::String(s) => {
                let s = s.trim_end_matches('\n');
                if let Some(c) = s.chars().find(|&c| proto::is_control(c)) {
                    let written = format!("{:?}", c);
                    self.errors
                        .push(proto::control_error(c, span, written.trim_matches('\'')));
                    return None;
                }
                let len = s.chars().count();
                if len > MAX_STRING {
                    self.errors.push(proto::string_too_long(span, len));
                    return None;
                }
                Some(Spanned::new(s.to_owned(), span))
            }
            Value::Number(n) => Some(Spanned::new(n.to_string(), span)),
            Value::Bool(b) => Some(Spanned::new(b.to_string(), span)),
            _ => {
                self.wrong_type("a string", v);
                None
            }
        }
    }

    /// A scalar parsed with one of the grammar's fragment rules. Spans point into the file
    /// when the scalar is found there as written, and at its line otherwise. `respan`
    /// applies a map to every span of a node (the parser's spans count from the scalar's
    /// first character).
    fn fragment<T>(
        &mut self,
        v: &Value,
        rule: Rule,
        what: &str,
        build: impl Fn(pest::iterators::Pair<'_, Rule>) -> Result<T, SyntaxError>,
        respan: impl Fn(&mut T, &dyn Fn(Span) -> Span),
    ) -> Option<T> {
        if let Value::Number(n) = v {
            if n.as_f64().is_some_and(|f| !f.is_finite()) {
                self.not_finite(n);
                return None;
            }
        }
        let text = self.string(v)?;
        let raw = self.value_here();
        let raw_text = self.text.get(raw.start..raw.end).unwrap_or("");
        let offset = if raw_text == text.value {
            Some(raw.start)
        } else if raw_text.len() >= 2
            && raw_text.get(1..raw_text.len() - 1) == Some(text.value.as_str())
        {
            Some(raw.start + 1)
        } else {
            None
        };
        // Spans count from the scalar's first character until they are placed below.
        let result = chars::check_fragment(&text.value, 0)
            .and_then(|()| parse_fragment(rule, &text.value, 0))
            .and_then(build);
        match (result, offset) {
            (Ok(mut node), Some(off)) => {
                respan(&mut node, &|s| s.shifted(off));
                Some(node)
            }
            (Ok(mut node), None) => {
                respan(&mut node, &|_| raw);
                Some(node)
            }
            (Err(mut e), off) => {
                if let Some(off) = off {
                    e = e.shifted(off);
                } else {
                    // In flow style the value's own place is not known; if it is written
                    // once in the region, point there.
                    let found = raw_text.match_indices(text.value.as_str()).map(|(i, _)| i);
                    let mut found = found.take(2);
                    e = match (found.next(), found.next()) {
                        (Some(i), None) if !text.value.is_empty() => e.shifted(raw.start + i),
                        _ => SyntaxError { span: raw, ..e },
                    };
                }
                if !e.message.starts_with(&format!("`{}`", text.value)) {
                    e.message = format!("in `{}`: {}", text.value, e.message);
                }
                if e.help.is_none() {
                    e.help = Some(format!("write {what}"));
                }
                self.errors.push(e);
                None
            }
        }
    }

    fn arg(&mut self, v: &Value) -> Option<Arg> {
        self.fragment(
            v,
            Rule::yaml_arg,
            "a quantity with its unit, such as `600 uL` or `1 min`",
            proto::arg,
            |a, f| match a {
                Arg::Quantity(q) => q.span = f(q.span),
                Arg::Ref(i) => i.span = f(i.span),
            },
        )
    }

    fn ident(&mut self, v: &Value) -> Option<Ident> {
        self.fragment(
            v,
            Rule::yaml_ident,
            "a name made of letters, digits and `_`",
            |p| Ok(proto::ident(p)),
            |i, f| i.span = f(i.span),
        )
    }

    fn new_name(&mut self, v: &Value) -> Option<Ident> {
        self.fragment(
            v,
            Rule::yaml_ident,
            "a name made of letters, digits and `_`",
            proto::new_name,
            |i, f| i.span = f(i.span),
        )
    }

    fn location(&mut self, v: &Value) -> Option<Location> {
        self.fragment(
            v,
            Rule::yaml_location,
            "a location such as `rack.A1`",
            proto::location,
            |l, f| {
                l.span = f(l.span);
                l.rack.span = f(l.rack.span);
                l.slot.span = f(l.slot.span);
            },
        )
    }

    fn count(&mut self, v: &Value) -> Option<Count> {
        if let Some(n) = v.as_u64() {
            return Some(Count::Literal(Spanned::new(n, self.value_here())));
        }
        if let Value::Number(n) = v {
            let span = self.value_here();
            match n.as_f64() {
                Some(f) if !f.is_finite() => self.not_finite(n),
                Some(f) if f >= 0.0 && f.fract() == 0.0 && f < 1e20 => self.error(
                    SyntaxCode::YamlValue,
                    span,
                    format!(
                        "YAML reads `{}` as a floating-point number, not a whole number",
                        self.text.get(span.start..span.end).unwrap_or("")
                    ),
                    "not a whole number",
                    Some(format!("write the count in digits only: `{f:.0}`")),
                ),
                _ => self.error(
                    SyntaxCode::YamlValue,
                    span,
                    format!("`{n}` is not a whole number of times"),
                    "not a count",
                    Some("a count is a whole number of 0 or more, such as `3`".into()),
                ),
            }
            return None;
        }
        self.fragment(
            v,
            Rule::yaml_count,
            "a whole number or the name of a `let`",
            proto::count,
            |c, f| match c {
                Count::Literal(n) => n.span = f(n.span),
                Count::Ref(i) => i.span = f(i.span),
            },
        )
    }

    fn bucket(&mut self, v: &Value) -> Option<BucketSpec> {
        self.fragment(
            v,
            Rule::yaml_bucket,
            "`bucket any`, `bucket 2` or `bucket opposite TUBE`",
            proto::bucket_spec,
            |b, f| {
                b.span = f(b.span);
                match &mut b.kind {
                    BucketKind::Any => {}
                    BucketKind::Opposite(i) => i.span = f(i.span),
                    BucketKind::Number(n) => n.span = f(n.span),
                }
            },
        )
    }

    fn lets(&mut self, v: &Value, items: &mut Vec<Item>) {
        let Some(map) = v.as_mapping() else {
            return self.wrong_type("a mapping of names to values", v);
        };
        for (k, val) in map {
            let Some(name) = k.as_str() else {
                let span = self.here();
                self.error(
                    SyntaxCode::YamlKey,
                    span,
                    "`let` names must be names",
                    "here",
                    None,
                );
                continue;
            };
            let name = name.to_owned();
            self.key(&name, |w| {
                let span = w.here();
                if !w.key_chars(&name, span) {
                    return;
                }
                let Some(ident) = w.ident(&Value::String(name.clone())) else {
                    return;
                };
                let ident = Ident {
                    name: ident.name,
                    span,
                };
                let value_span = w.value_here();
                let value = match val {
                    Value::Number(n) => match n.as_f64() {
                        Some(f) if f.is_finite() => {
                            Some(Literal::Number(Spanned::new(f, value_span)))
                        }
                        _ => {
                            w.not_finite(n);
                            None
                        }
                    },
                    Value::String(s) => {
                        match parse_fragment(Rule::yaml_literal, s, 0).and_then(proto::literal) {
                            Ok(mut lit) => {
                                if let Literal::Quantity(q) = &mut lit {
                                    q.span = value_span;
                                }
                                if let Literal::Number(n) = &mut lit {
                                    n.span = value_span;
                                }
                                Some(lit)
                            }
                            Err(_) => {
                                w.error(
                                    SyntaxCode::YamlValue,
                                    value_span,
                                    format!("`{}` is not a quantity or a number", s.escape_debug()),
                                    "not a value",
                                    Some("`let` holds a quantity such as `90 s` or a whole number such as `3`".into()),
                                );
                                None
                            }
                        }
                    }
                    other => {
                        w.wrong_type("a quantity or a number", other);
                        None
                    }
                };
                if let Some(value) = value {
                    items.push(Item::Let(Let {
                        name: ident,
                        value,
                        span,
                    }));
                }
            });
        }
    }

    fn tubes(&mut self, v: &Value, items: &mut Vec<Item>) {
        let Some(seq) = v.as_sequence() else {
            return self.wrong_type("a list of tubes", v);
        };
        for (i, t) in seq.iter().enumerate() {
            self.with(P::Index(i), |w| {
                let span = w.here();
                let Some(map) = t.as_mapping() else {
                    return w.wrong_type(
                        "a tube: `name`, `volume`, and optionally `at` and `color`",
                        t,
                    );
                };
                w.check_keys(map, TUBE_KEYS, "a tube");
                let name = w.required(map, "name", "a tube", |w, v| w.new_name(v));
                let volume = w.required(map, "volume", "a tube", |w, v| w.arg(v));
                let at = map.get("at").and_then(|v| w.key("at", |w| w.location(v)));
                let color_key = if map.contains_key("colour") {
                    "colour"
                } else {
                    "color"
                };
                let color = map
                    .get(color_key)
                    .and_then(|v| w.key(color_key, |w| w.ident(v)));
                if let (Some(name), Some(volume)) = (name, volume) {
                    items.push(Item::Tube(Tube {
                        name,
                        volume,
                        at,
                        color,
                        span,
                    }));
                }
            });
        }
    }

    fn required<T>(
        &mut self,
        map: &Mapping,
        key: &str,
        context: &str,
        f: impl FnOnce(&mut Self, &Value) -> Option<T>,
    ) -> Option<T> {
        match map.get(key) {
            Some(v) => self.key(key, |w| f(w, v)),
            // A key that only looks like this one has been reported already.
            None if map
                .keys()
                .filter_map(Value::as_str)
                .any(|k| chars::ascii_skeleton(k).as_deref() == Some(key)) =>
            {
                None
            }
            None => {
                let span = self.here();
                self.error(
                    SyntaxCode::YamlValue,
                    span,
                    format!("{context} needs `{key}`"),
                    "here",
                    None,
                );
                None
            }
        }
    }

    fn step_items(&mut self, v: &Value) -> Vec<Item> {
        let Some(seq) = v.as_sequence() else {
            self.wrong_type("a list of steps", v);
            return Vec::new();
        };
        let mut out = Vec::new();
        for (i, s) in seq.iter().enumerate() {
            let item = self.with(P::Index(i), |w| w.step_item(s));
            out.extend(item);
        }
        out
    }

    fn step_item(&mut self, v: &Value) -> Option<Item> {
        let span = self.here();
        let Some(map) = v.as_mapping() else {
            self.wrong_type("a step (`step:` and `do:`) or a `repeat:` with `steps:`", v);
            return None;
        };
        if map.contains_key("repeat") {
            self.check_keys(map, &["repeat", "steps"], "a repeat of steps");
            let count = self.required(map, "repeat", "a repeat", |w, v| w.count(v))?;
            let body = self.required(map, "steps", "a repeat of steps", |w, v| {
                w.nested(|w| Some(w.step_items(v)))
            })?;
            return Some(Item::Repeat(Repeat { count, body, span }));
        }
        self.check_keys(map, &["step", "do"], "a step");
        let name = self.required(map, "step", "a step", |w, v| w.string(v))?;
        let actions = match map.get("do") {
            Some(v) => self.key("do", |w| w.nested(|w| Some(w.actions(v))))?,
            None => Vec::new(),
        };
        Some(Item::Step(Step {
            name,
            actions,
            span,
        }))
    }

    fn actions(&mut self, v: &Value) -> Vec<Action> {
        let Some(seq) = v.as_sequence() else {
            self.wrong_type("a list of actions", v);
            return Vec::new();
        };
        let mut out = Vec::new();
        for (i, a) in seq.iter().enumerate() {
            let act = self.with(P::Index(i), |w| w.action(a));
            out.extend(act);
        }
        out
    }

    fn action(&mut self, v: &Value) -> Option<Action> {
        let span = self.here();
        let simple = |kind| Some(Action { kind, span });
        if let Some(word) = v.as_str() {
            return match word.trim() {
                "detect" => simple(ActionKind::Detect),
                "home" => simple(ActionKind::Home),
                other => {
                    let help = did_you_mean(other, ["detect", "home"].into_iter().chain(ACTION_KEYS.iter().copied()))
                        .unwrap_or_else(|| "a bare action is `detect` or `home`; the others are mappings such as `load: lysate`".into());
                    self.error(
                        SyntaxCode::YamlValue,
                        span,
                        format!("unknown action `{other}`"),
                        "not an action",
                        Some(help),
                    );
                    None
                }
            };
        }
        let Some(map) = v.as_mapping() else {
            self.wrong_type("an action", v);
            return None;
        };
        let kinds: Vec<&str> = map
            .keys()
            .filter_map(|k| k.as_str())
            .filter(|k| ACTION_KEYS.contains(k))
            .collect();
        let [kind] = kinds.as_slice() else {
            let msg = if kinds.is_empty() {
                "this is not an action"
            } else {
                "an action must have exactly one kind"
            };
            let help = format!("an action starts with one of {}", ACTION_KEYS.join(", "));
            let first = map
                .keys()
                .next()
                .and_then(|k| k.as_str())
                .map(str::to_owned);
            let help = first
                .and_then(|f| did_you_mean(&f, ACTION_KEYS.iter().copied()))
                .unwrap_or(help);
            self.error(SyntaxCode::YamlKey, span, msg, "here", Some(help));
            return None;
        };
        let kind = *kind;
        let (allowed, context): (&[&str], &str) = match kind {
            "load" => (&["load", "into"], "`load`"),
            "unload" => (&["unload", "to"], "`unload`"),
            "spin" => (&["spin", "for"], "`spin`"),
            "wait" => (&["wait"], "`wait`"),
            "pause" => (&["pause"], "`pause`"),
            "fill" => (&["fill", "to"], "`fill`"),
            "place" => (&["place", "at"], "`place`"),
            _ => (&["repeat", "do"], "`repeat`"),
        };
        self.check_keys(map, allowed, context);
        let kind = match kind {
            "load" => {
                let tube = self.required(map, "load", context, |w, v| w.ident(v));
                let bucket = self.required(map, "into", context, |w, v| w.bucket(v));
                ActionKind::Load {
                    tube: tube?,
                    bucket: bucket?,
                }
            }
            "unload" => {
                let tube = self.required(map, "unload", context, |w, v| w.ident(v))?;
                let to = map
                    .get("to")
                    .and_then(|v| self.key("to", |w| w.location(v)));
                if map.contains_key("to") && to.is_none() {
                    return None;
                }
                ActionKind::Unload { tube, to }
            }
            "spin" => {
                let speed = self.required(map, "spin", context, |w, v| w.arg(v));
                let duration = self.required(map, "for", context, |w, v| w.arg(v));
                ActionKind::Spin {
                    speed: speed?,
                    duration: duration?,
                }
            }
            "wait" => ActionKind::Wait {
                duration: self.required(map, "wait", context, |w, v| w.arg(v))?,
            },
            "pause" => ActionKind::Pause {
                message: self.required(map, "pause", context, |w, v| w.string(v))?,
            },
            "fill" => {
                let tube = self.required(map, "fill", context, |w, v| w.ident(v));
                let volume = self.required(map, "to", context, |w, v| w.arg(v));
                ActionKind::Fill {
                    tube: tube?,
                    volume: volume?,
                }
            }
            "place" => {
                let tube = self.required(map, "place", context, |w, v| w.ident(v));
                let at = self.required(map, "at", context, |w, v| w.location(v));
                ActionKind::Place {
                    tube: tube?,
                    at: at?,
                }
            }
            _ => {
                let count = self.required(map, "repeat", context, |w, v| w.count(v));
                let body =
                    self.required(map, "do", context, |w, v| w.nested(|w| Some(w.actions(v))));
                ActionKind::Repeat(Repeat {
                    count: count?,
                    body: body?,
                    span,
                })
            }
        };
        Some(Action { kind, span })
    }
}

fn describe(v: &Value) -> &'static str {
    match v {
        Value::Null => "nothing",
        Value::Bool(_) => "true/false",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Sequence(_) => "a list",
        Value::Mapping(_) => "a mapping",
        Value::Tagged(_) => "a tagged value",
    }
}
