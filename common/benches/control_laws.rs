//! Micro-benchmarks of the control laws (`common::control`): one follower update against the
//! number of neighbours in its range-sensor view, and one leader update on a circle and an
//! ellipse. Run with `cargo bench -p common --bench control_laws`; docs/micro-benchmarks.md
//! holds the medians measured on the project's machine.
//!
//! The inputs are those of `scenarios/paper-simulation.toml`. Every neighbour lies strictly
//! between r_d and R_d, so that each one costs a real barrier gradient (eq. 10) rather than the
//! early exit outside the sensing range; the follower sits outside the ring (ρ ≈ 74 cm > r₁),
//! so the region term (eq. 7) is computed too, and ρ > 0, so circulation and the Remark 2
//! compensation are as well: the worst case of a follower update for a given neighbour count.

use common::control::{
    avoidance_force, centripetal_compensation, circulation, follower_control, leader_control,
    region_force, Barrier, CurveSpec, FollowerGains, LeaderGains, Ring, V2,
};
use common::messages::{all_finite, vec2, Neighbours, MAX_NEIGHBOURS};
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use std::hint::black_box;

const NEIGHBOUR_COUNTS: [usize; 7] = [0, 1, 2, 4, 8, 16, 32];

const GAINS: FollowerGains = FollowerGains {
    k1: 6.0,
    k2: 6.0,
    b: 2.25,
    omega: 100.0,
    centripetal: 1.0,
};
const RING: Ring = Ring {
    r_outer: 60.0,
    r_inner: 20.0,
};
const BARRIER: Barrier = Barrier {
    k: 20.0,
    sensing_range: 25.0,
    safe_distance: 10.0,
};

/// `n` relative positions q_i − q_j, spread over angles and over distances in (r_d, R_d).
fn neighbours(n: usize) -> Vec<V2> {
    (0..n)
        .map(|j| {
            let angle = j as f64 * 2.399_963; // golden angle: no two alike
            let r = 11.0 + 13.0 * ((j as f64 * 0.618_034) % 1.0); // 11..24 cm
            let q = V2::new(r * angle.cos(), r * angle.sin());
            let s = q.norm_squared();
            assert!(
                s > BARRIER.safe_distance.powi(2) && s < BARRIER.sensing_range.powi(2),
                "neighbour {j} must lie inside R_d and outside r_d"
            );
            q
        })
        .collect()
}

/// The same view as it arrives on `robot/<id>/neighbours`.
fn wire_view(rel: &[V2]) -> Neighbours {
    let mut v = Neighbours {
        count: rel.len() as u32,
        valid: 1,
        ..Default::default()
    };
    for (slot, q) in v.rel.iter_mut().zip(rel) {
        *slot = [q.x, q.y];
    }
    v
}

/// A follower's state and its leader's, the same for every follower benchmark: (q, v, q_ℓ, v_ℓ).
const FOLLOWER_STATE: (V2, V2, V2, V2) = (
    V2::new(70.0, 25.0),
    V2::new(-3.0, 12.0),
    V2::new(0.0, 0.0),
    V2::new(0.0, -4.0),
);

fn follower(c: &mut Criterion) {
    follower_law(c);
    follower_update_from_wire(c);
    follower_terms(c);
}

fn follower_law(c: &mut Criterion) {
    assert_eq!(*NEIGHBOUR_COUNTS.last().unwrap_or(&0), MAX_NEIGHBOURS);
    let (q, v, q_leader, v_leader) = FOLLOWER_STATE;

    let mut g = c.benchmark_group("follower_control");
    for &n in &NEIGHBOUR_COUNTS {
        let rel = neighbours(n);
        // Check once that the barrier term is really active.
        let t = follower_control(&GAINS, &RING, &BARRIER, q, v, q_leader, v_leader, &rel);
        assert!(n == 0 || t.avoidance != V2::zeros());
        assert!(t.tracking != V2::zeros() && t.centripetal != V2::zeros());
        g.throughput(Throughput::Elements(1));
        g.bench_with_input(BenchmarkId::from_parameter(n), &rel, |b, rel| {
            b.iter(|| {
                follower_control(
                    black_box(&GAINS),
                    black_box(&RING),
                    black_box(&BARRIER),
                    black_box(q),
                    black_box(v),
                    black_box(q_leader),
                    black_box(v_leader),
                    black_box(rel.as_slice()),
                )
            })
        });
    }
    g.finish();
}

fn follower_update_from_wire(c: &mut Criterion) {
    let (q, v, q_leader, v_leader) = FOLLOWER_STATE;
    // What the follower process does per frame around the law (follower::Follower::step without
    // the clock read): check the wire view, copy it into a Vec<V2>, then the law.
    let mut g = c.benchmark_group("follower_update_from_wire");
    for &n in &NEIGHBOUR_COUNTS {
        let view = wire_view(&neighbours(n));
        g.bench_with_input(BenchmarkId::from_parameter(n), &view, |b, view| {
            b.iter(|| {
                let view = black_box(view);
                let count = (view.count as usize).min(MAX_NEIGHBOURS);
                let mut rel: Vec<V2> = Vec::new();
                if all_finite(&view.rel[..count]) {
                    rel.extend(view.rel[..count].iter().map(|r| vec2(*r)));
                }
                follower_control(
                    &GAINS,
                    &RING,
                    &BARRIER,
                    black_box(q),
                    black_box(v),
                    black_box(q_leader),
                    black_box(v_leader),
                    &rel,
                )
            })
        });
    }
    g.finish();
}

fn follower_terms(c: &mut Criterion) {
    let (q, _, q_leader, _) = FOLLOWER_STATE;
    // The terms alone, for the breakdown.
    let mut g = c.benchmark_group("follower_terms");
    let d = q - q_leader;
    let rho = d.norm();
    let e_c = -d / rho;
    g.bench_function("region_force", |b| {
        b.iter(|| region_force(black_box(&RING), 6.0, 6.0, black_box(d)))
    });
    let one = neighbours(1);
    g.bench_function("avoidance_force/1", |b| {
        b.iter(|| avoidance_force(black_box(&BARRIER), black_box(one.as_slice())))
    });
    g.bench_function("circulation", |b| {
        b.iter(|| circulation(black_box(100.0), black_box(e_c)))
    });
    g.bench_function("centripetal_compensation", |b| {
        b.iter(|| {
            centripetal_compensation(
                black_box(1.0),
                black_box(100.0),
                black_box(2.25),
                black_box(rho),
                black_box(e_c),
            )
        })
    });
    g.finish();
}

fn leader(c: &mut Criterion) {
    let gains = LeaderGains {
        k: 5e-5,
        b: 5.0,
        omega: 20.0,
    };
    let curves = [
        (
            "circle",
            CurveSpec::Circle {
                center: [0.0, 0.0],
                radius: 200.0,
            },
        ),
        (
            "ellipse",
            CurveSpec::Ellipse {
                center: [10.0, -5.0],
                semi_axes: [250.0, 150.0],
            },
        ),
    ];
    // Off the curve, moving: every term of eq. (2) is non-zero.
    let q = V2::new(150.0, 90.0);
    let v = V2::new(2.0, -3.0);
    let mut g = c.benchmark_group("leader_control");
    for (name, curve) in &curves {
        let t = leader_control(curve, &gains, q, v);
        assert!(t.tracking != V2::zeros() && t.circulation != V2::zeros());
        g.bench_with_input(BenchmarkId::from_parameter(name), curve, |b, curve| {
            b.iter(|| {
                leader_control(
                    black_box(curve),
                    black_box(&gains),
                    black_box(q),
                    black_box(v),
                )
            })
        });
    }
    g.finish();
}

criterion_group!(benches, follower, leader);
criterion_main!(benches);
