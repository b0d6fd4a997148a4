//! Every file in `protocols/invalid/` triggers exactly one error, whose code its first line
//! names (`# expect: labrun::…`), and its rendered diagnostic is snapshot-tested (plain, 80
//! columns).

mod common;

use common::{expected_code, refused, rel, root};

#[test]
fn invalid_protocols() {
    std::env::set_current_dir(root()).expect("crate root");
    insta::glob!("../protocols/invalid", "*.{proto,yaml}", |path| {
        let rel = rel(path);
        let bytes = std::fs::read(path).expect("fixture");
        let (d, rendered) = refused(&rel);
        assert_eq!(
            d.error_count(),
            1,
            "{} gives {} errors:\n{rendered}",
            rel.display(),
            d.error_count()
        );
        match expected_code(&bytes) {
            Some(code) => assert_eq!(d.codes()[0], code, "{}:\n{rendered}", rel.display()),
            None => assert!(
                bytes.is_empty(),
                "{} lacks its `# expect:` line",
                rel.display()
            ),
        }
        insta::assert_snapshot!(rendered);
    });
}

#[test]
fn there_are_at_least_25_invalid_protocols() {
    let n = common::protocols_in("protocols/invalid").len();
    assert!(n >= 25, "only {n} invalid protocols");
}
