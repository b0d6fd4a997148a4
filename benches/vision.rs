//! The default preset on one 1280x720 frame, on one thread (target: at most 5 ms median), and
//! the paper preset beside it.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use labrun::machine::{builtin, load_machine, Preset};
use labrun::vision::detect::Detector;
use labrun::vision::render::{render, set_scene, Conditions};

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
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
