//! Parse, validate and generate G-code for a generated 10,000-step protocol (the target is
//! under 50 ms on one core), and each stage alone.

use std::hint::black_box;
use std::path::Path;

use criterion::{criterion_group, criterion_main, Criterion};
use labrun::codegen::{generate, Options};
use labrun::driver::compile_bytes;
use labrun::machine::{builtin, load_machine};
use labrun::plan::lower;
use labrun::syntax::{parse_proto, Format};

/// `blocks` step blocks of five actions each: load, load, spin, unload, unload.
fn protocol(blocks: usize) -> String {
    let mut s = String::from("protocol \"bench\" {\n  machine \"benchtop\"\n  let t = 30 s\n");
    s.push_str(
        "  tube a 600 uL at rack.A1 color orange\n  tube b 600 uL at rack.A2 color yellow\n",
    );
    for i in 0..blocks {
        s.push_str(&format!(
            "  step \"cycle {i}\" {{\n    load a into bucket any\n    load b into bucket opposite a\n    spin 6708 xg for t\n    unload a to rack.B1\n    unload b\n  }}\n  step \"back {i}\" {{\n    pause \"swap\"\n    place a at rack.A1\n  }}\n"
        ));
    }
    s.push_str("}\n");
    s
}

fn bench(c: &mut Criterion) {
    // 1,429 blocks of 7 actions: 10,003 protocol steps.
    let text = protocol(1429);
    let machine = load_machine(builtin("benchtop").unwrap()).unwrap();
    let ast = parse_proto(&text).expect("parses");
    let lowered = lower(&ast, &machine, &text);
    let plan = lowered.plan.expect("valid");
    let user_steps = plan.steps.iter().filter(|s| !s.is_added()).count();
    assert!(user_steps >= 10_000, "{user_steps} steps");

    let mut g = c.benchmark_group("10k_steps");
    g.sample_size(30);
    g.bench_function("parse", |b| {
        b.iter(|| parse_proto(black_box(&text)).unwrap())
    });
    g.bench_function("validate", |b| {
        b.iter(|| lower(black_box(&ast), &machine, &text))
    });
    g.bench_function("codegen", |b| {
        b.iter(|| {
            generate(black_box(&plan), &machine, Options::default())
                .unwrap()
                .render()
        })
    });
    g.bench_function("compile", |b| {
        b.iter(|| {
            compile_bytes(
                "bench.proto",
                black_box(text.as_bytes()),
                Format::Proto,
                Path::new(""),
                None,
            )
            .unwrap()
        })
    });
    g.bench_function("all", |b| {
        b.iter(|| {
            let c = compile_bytes(
                "bench.proto",
                black_box(text.as_bytes()),
                Format::Proto,
                Path::new(""),
                None,
            )
            .unwrap();
            generate(&c.plan, &c.machine, Options::default())
                .unwrap()
                .render()
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
