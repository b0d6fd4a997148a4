//! The syntax tree both front ends (`.proto` and YAML) produce. It records what was written,
//! with spans; names are not resolved and quantities keep their written units.

use crate::span::{Span, Spanned};
use crate::units::Unit;

#[derive(Debug, Clone, PartialEq)]
pub struct Protocol {
    pub name: Spanned<String>,
    pub items: Vec<Item>,
    pub span: Span,
}

#[derive(Debug, Clone, PartialEq)]
pub enum Item {
    Machine(Spanned<String>),
    Let(Let),
    Tube(Tube),
    Step(Step),
    Repeat(Repeat<Item>),
}

#[derive(Debug, Clone, PartialEq)]
pub struct Ident {
    pub name: String,
    pub span: Span,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Let {
    pub name: Ident,
    pub value: Literal,
    pub span: Span,
}

#[derive(Debug, Clone, PartialEq)]
pub enum Literal {
    Quantity(Quantity),
    Number(Spanned<f64>),
}

impl Literal {
    pub fn span(&self) -> Span {
        match self {
            Literal::Quantity(q) => q.span,
            Literal::Number(n) => n.span,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quantity {
    pub value: f64,
    pub unit: Unit,
    pub span: Span,
}

/// A quantity written out, or the name of a `let` constant holding one.
#[derive(Debug, Clone, PartialEq)]
pub enum Arg {
    Quantity(Quantity),
    Ref(Ident),
}

impl Arg {
    pub fn span(&self) -> Span {
        match self {
            Arg::Quantity(q) => q.span,
            Arg::Ref(i) => i.span,
        }
    }
}

/// A repeat count written out, or the name of a `let` constant holding one.
#[derive(Debug, Clone, PartialEq)]
pub enum Count {
    Literal(Spanned<u64>),
    Ref(Ident),
}

impl Count {
    pub fn span(&self) -> Span {
        match self {
            Count::Literal(n) => n.span,
            Count::Ref(i) => i.span,
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct Tube {
    pub name: Ident,
    pub volume: Arg,
    pub at: Option<Location>,
    pub color: Option<Ident>,
    pub span: Span,
}

/// `rack.A1`: a rack of the machine and a slot in it.
#[derive(Debug, Clone, PartialEq)]
pub struct Location {
    pub rack: Ident,
    pub slot: Spanned<String>,
    pub span: Span,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    pub name: Spanned<String>,
    pub actions: Vec<Action>,
    pub span: Span,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Repeat<T> {
    pub count: Count,
    pub body: Vec<T>,
    pub span: Span,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Action {
    pub kind: ActionKind,
    pub span: Span,
}

#[derive(Debug, Clone, PartialEq)]
pub enum ActionKind {
    Detect,
    Home,
    Load { tube: Ident, bucket: BucketSpec },
    Unload { tube: Ident, to: Option<Location> },
    Spin { speed: Arg, duration: Arg },
    Wait { duration: Arg },
    Pause { message: Spanned<String> },
    Fill { tube: Ident, volume: Arg },
    Place { tube: Ident, at: Location },
    Repeat(Repeat<Action>),
}

#[derive(Debug, Clone, PartialEq)]
pub struct BucketSpec {
    pub kind: BucketKind,
    pub span: Span,
}

#[derive(Debug, Clone, PartialEq)]
pub enum BucketKind {
    Any,
    Opposite(Ident),
    /// 1-based, as written.
    Number(Spanned<u64>),
}
