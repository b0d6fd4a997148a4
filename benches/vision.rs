//! The default preset on one 1280x720 frame, on one thread (target: at most 5 ms median), and
//! the paper preset beside it; then the default preset on a frame of the hardest family
//! (`varied`, hard conditions).

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use labrun::machine::{builtin, load_machine, Preset};
use labrun::sim::render::{render, set_scene, Conditions};
use labrun::sim::varied;
use labrun::vision::detect::Detector;
use labrun::vision::Method;

fn bench(c: &mut Criterion) {
    opencv::core::set_num_threads(1).expect("one OpenCV thread");
    let m = load_machine(builtin("benchtop").unwrap()).unwrap();
    // A hard frame: seed 2026, frame 0 of the randomised set.
    let (img, _) = render(&m, &set_scene(&m, 2026, 0, Conditions::Hard)).expect("renders");
    let mut g = c.benchmark_group("detect_1280x720");
    g.sample_size(50);
    for (name, preset) in [("default", Preset::Default), ("paper", Preset::Paper)] {
        let d = Detector::new(&m, preset);
        g.bench_function(name, |b| {
            b.iter(|| d.detect(black_box(&img), "bench").unwrap())
        });
    }
    // The hardest family: seed 2026, frame 0 of its hard set. The default preset must find
    // the rotor there by its holes, or this measures the paper fallback instead.
    let (img, _) = varied::render(&m, &varied::set_scene(&m, 2026, 0, true)).expect("renders");
    let d = Detector::new(&m, Preset::Default);
    let method = d.detect(&img, "bench").unwrap().method;
    assert_eq!(method, Method::Holes, "the varied bench frame fell back");
    g.bench_function("default_varied", |b| {
        b.iter(|| d.detect(black_box(&img), "bench").unwrap())
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
