//! The cost of one recorded row, in one run: `recording::format_row` (the `ryu` and `itoa` forms the
//! server and the simulator write) against the same text through `Display` (`format_row_display`, the
//! formatting it replaced, kept here as the baseline), on rows with the sizes a session records
//! (mm, mm/s, seconds, a probability), and the reader's parse of the same lines.
//!
//! `cargo bench -p iart-data --bench recording`

use std::fmt::Write as _;
use std::hint::black_box;
use std::path::Path;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use iart_data::recording::{self, Row};
use rand::{Rng, SeedableRng};

/// What `format_row` wrote before: every number through `Display`.
fn format_row_display(out: &mut String, row: &Row) {
    let _ = write!(out, "{},{}", row.seq, row.t);
    for f in row.features.iter().chain(row.pos.iter()) {
        if f.is_nan() {
            out.push_str(",NaN");
        } else {
            let _ = write!(out, ",{f}");
        }
    }
    let _ = write!(out, ",{},", row.label);
    if row.p_assist.is_nan() {
        out.push_str("NaN");
    } else {
        let _ = write!(out, "{}", row.p_assist);
    }
    let _ = writeln!(out, ",{},{}", row.assist, row.source);
}

/// A second of a session at 30 Hz, with the values' usual sizes.
fn rows() -> Vec<Row> {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(5);
    (0..30u32)
        .map(|k| {
            let e: [f32; 3] = std::array::from_fn(|_| rng.random_range(-15.0..15.0));
            Row {
                seq: 1_000 + k,
                t: 33.3 + f64::from(k) / 30.0,
                features: [
                    e[0],
                    e[1],
                    e[2],
                    (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt(),
                    if k % 7 == 0 {
                        f32::INFINITY
                    } else {
                        rng.random_range(5.0..80.0)
                    },
                    rng.random_range(0.0..90.0),
                    1.0,
                ],
                pos: std::array::from_fn(|_| rng.random_range(-60.0..60.0)),
                label: 1,
                p_assist: rng.random_range(0.0..1.0),
                assist: 0,
                source: 1,
            }
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let rows = rows();
    let mut g = c.benchmark_group("recording_row");
    g.throughput(Throughput::Elements(rows.len() as u64));
    let mut out = String::with_capacity(8192);
    g.bench_function("format_row", |b| {
        b.iter(|| {
            out.clear();
            for r in &rows {
                recording::format_row(&mut out, black_box(r));
            }
            black_box(out.len())
        })
    });
    g.bench_function("format_row_display", |b| {
        b.iter(|| {
            out.clear();
            for r in &rows {
                format_row_display(&mut out, black_box(r));
            }
            black_box(out.len())
        })
    });
    let mut text = recording::header_line();
    for r in &rows {
        recording::format_row(&mut text, r);
    }
    let mut display = String::new();
    for r in &rows {
        format_row_display(&mut display, r);
    }
    assert_eq!(
        text.split_once('\n').map(|(_, body)| body),
        Some(display.as_str()),
        "the two forms must write the same text"
    );
    g.bench_function("parse", |b| {
        b.iter(|| {
            recording::parse_str(Path::new("bench.csv"), black_box(&text)).map(|r| r.rows.len())
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
