//! Every file in `protocols/invalid/` triggers exactly one error, whose code its first line
//! names (`# expect: labrun::…`), and its rendered diagnostic is snapshot-tested (plain, 80
//! columns).

mod common;

use common::{rel, root};
use labrun::driver::compile_file;

fn expected_code(text: &str) -> Option<String> {
    text.lines()
        .next()?
        .strip_prefix("# expect:")
        .map(|c| c.trim().to_owned())
}

#[test]
fn invalid_protocols() {
    std::env::set_current_dir(root()).expect("crate root");
    insta::glob!("../protocols/invalid", "*.{proto,yaml}", |path| {
        let rel = rel(path);
        let bytes = std::fs::read(path).expect("fixture");
        let d = match compile_file(&rel, None) {
            Ok(c) => panic!(
                "{} compiled ({} steps) but should not",
                rel.display(),
                c.plan.steps.len()
            ),
            Err(d) => d,
        };
        let rendered = d.render(common::SNAPSHOT_STYLE);
        assert_eq!(
            d.error_count(),
            1,
            "{} gives {} errors:\n{rendered}",
            rel.display(),
            d.error_count()
        );
        let text = String::from_utf8_lossy(&bytes);
        match expected_code(&text) {
            Some(code) => assert_eq!(d.codes()[0], code, "{}:\n{rendered}", rel.display()),
            None => assert!(
                bytes.is_empty(),
                "{} lacks its `# expect:` line",
                rel.display()
            ),
        }
        assert!(!rendered.contains('\u{1b}'), "snapshots carry no colour");
        insta::assert_snapshot!(rendered);
    });
}

#[test]
fn there_are_at_least_25_invalid_protocols() {
    let n = std::fs::read_dir(root().join("protocols/invalid"))
        .expect("protocols/invalid")
        .filter(|e| e.as_ref().is_ok_and(|e| e.path().is_file()))
        .count();
    assert!(n >= 25, "only {n} invalid protocols");
}
