//! The paper's control laws as pure functions (Lin, Sanchez-Porras & Liu 2015, eq. 2–13).
//! Conventions (docs/design.md): cm and s, x right, y up, positive ω circulates clockwise,
//! J = [[0, 1], [−1, 0]] turns a vector a quarter turn clockwise.

use nalgebra::{Matrix2, Vector2};

pub type V2 = Vector2<f64>;

/// A quarter turn clockwise.
pub fn j_cw() -> Matrix2<f64> {
    Matrix2::new(0.0, 1.0, -1.0, 0.0)
}

/// The closed curve C, known to the leader alone (Assumption 1), as an implicit function f(q) = 0.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CurveSpec {
    /// f = |q − c|² − r², the paper's own form (Section 4: f = x² + y² − 200²).
    Circle { center: [f64; 2], radius: f64 },
    /// f = ((x − cx)/a)² + ((y − cy)/b)² − 1.
    Ellipse {
        center: [f64; 2],
        semi_axes: [f64; 2],
    },
}

impl CurveSpec {
    pub fn center(&self) -> V2 {
        match *self {
            CurveSpec::Circle { center, .. } | CurveSpec::Ellipse { center, .. } => {
                V2::new(center[0], center[1])
            }
        }
    }

    /// f(q) and ∇f(q).
    pub fn implicit(&self, q: V2) -> (f64, V2) {
        let d = q - self.center();
        match *self {
            CurveSpec::Circle { radius, .. } => (d.norm_squared() - radius * radius, 2.0 * d),
            CurveSpec::Ellipse { semi_axes, .. } => {
                let (a2, b2) = (semi_axes[0] * semi_axes[0], semi_axes[1] * semi_axes[1]);
                (
                    d.x * d.x / a2 + d.y * d.y / b2 - 1.0,
                    V2::new(2.0 * d.x / a2, 2.0 * d.y / b2),
                )
            }
        }
    }

    /// Euclidean distance from q to the curve (exact for the circle; Newton on the ellipse's
    /// parameter otherwise), used by the summary, never by a controller.
    pub fn distance(&self, q: V2) -> f64 {
        let d = q - self.center();
        match *self {
            CurveSpec::Circle { radius, .. } => (d.norm() - radius).abs(),
            CurveSpec::Ellipse { semi_axes, .. } => {
                let (a, b) = (semi_axes[0], semi_axes[1]);
                let mut best = f64::INFINITY;
                // Coarse scan, then Newton on g(θ) = d/dθ ½|p(θ) − d|².
                let n = 64;
                let mut theta0 = 0.0;
                for i in 0..n {
                    let th = i as f64 * std::f64::consts::TAU / n as f64;
                    let p = V2::new(a * th.cos(), b * th.sin());
                    let dist = (p - d).norm();
                    if dist < best {
                        best = dist;
                        theta0 = th;
                    }
                }
                let mut th = theta0;
                for _ in 0..20 {
                    let (s, c) = th.sin_cos();
                    let p = V2::new(a * c, b * s);
                    let dp = V2::new(-a * s, b * c);
                    let ddp = V2::new(-a * c, -b * s);
                    let g = (p - d).dot(&dp);
                    let h = dp.dot(&dp) + (p - d).dot(&ddp);
                    if h.abs() < 1e-12 {
                        break;
                    }
                    th -= g / h;
                }
                let p = V2::new(a * th.cos(), b * th.sin());
                best.min((p - d).norm())
            }
        }
    }
}

/// The leader's gains, eq. (2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LeaderGains {
    pub k: f64,
    pub b: f64,
    pub omega: f64,
}

/// The terms of a control input, and their sum.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ControlTerms {
    /// Leader: curve tracking −k∇(f²). Follower: region −k₁∇f₁² − k₂∇f₂².
    pub tracking: V2,
    pub damping: V2,
    pub avoidance: V2,
    pub circulation: V2,
    pub centripetal: V2,
    pub u: V2,
}

/// eq. (2)–(5): u = −k ∇(f²) − b v + ω J n, with ∇(f²) = 2 f ∇f and n = ∇f/|∇f|.
///
/// The circulation follows the paper's words and figures, not its formula (docs/deviations.md):
/// eq. (3)–(5) taken literally, e′ = ∇f²/|∇f²| = sign(f)·n turned by R_θ with θ = −π/2 where
/// f > 0 and π/2 otherwise, give ω Jᵀ n on both sides of C, counter-clockwise for ω > 0. The
/// text under eq. (5) and Figs. 5–6 say clockwise for ω > 0, which is what e′ gives when it
/// points "towards the direction of decreasing f²" (−sign(f)·n), as the paper also says: then
/// ω J n on both sides, a form that is also defined on C.
pub fn leader_control(curve: &CurveSpec, gains: &LeaderGains, q: V2, v: V2) -> ControlTerms {
    let (f, grad_f) = curve.implicit(q);
    let tracking = -gains.k * (2.0 * f * grad_f);
    let damping = -gains.b * v;
    let norm = grad_f.norm();
    // ∇f vanishes only at the curve's centre, where no direction of circulation exists.
    let circulation = if norm > 0.0 {
        gains.omega * (j_cw() * (grad_f / norm))
    } else {
        V2::zeros()
    };
    ControlTerms {
        tracking,
        damping,
        avoidance: V2::zeros(),
        circulation,
        centripetal: V2::zeros(),
        u: tracking + damping + circulation,
    }
}

/// The ring around the leader, eq. (7)–(8): r_inner = r₂ < r₁ = r_outer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ring {
    pub r_outer: f64,
    pub r_inner: f64,
}

/// Collision avoidance, eq. (9)–(10).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Barrier {
    pub k: f64,
    /// R_d
    pub sensing_range: f64,
    /// r_d
    pub safe_distance: f64,
}

/// One follower's gains, eq. (6) and (13), plus the Remark 2 compensation gain.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FollowerGains {
    pub k1: f64,
    pub k2: f64,
    pub b: f64,
    pub omega: f64,
    pub centripetal: f64,
}

/// −k₁∇f₁² − k₂∇f₂² for d = q_i − q_ℓ: zero inside the ring, pulling in from outside r₁ and
/// pushing out from inside r₂.
pub fn region_force(ring: &Ring, k1: f64, k2: f64, d: V2) -> V2 {
    let rho2 = d.norm_squared();
    let r1 = ring.r_outer * ring.r_outer;
    let r2 = ring.r_inner * ring.r_inner;
    if rho2 > r1 {
        -k1 * (4.0 * (rho2 - r1) * d)
    } else if rho2 < r2 {
        -k2 * (-4.0 * (r2 - rho2) * d)
    } else {
        V2::zeros()
    }
}

/// ∇_i f^a_ij of eq. (10) for q_ij = q_i − q_j: zero outside R_d, and zero inside r_d where the
/// paper's gradient is zero too (docs/design.md: a fast approach can pass the barrier; it is measured).
pub fn avoidance_gradient(barrier: &Barrier, q_ij: V2) -> V2 {
    let s = q_ij.norm_squared();
    let big = barrier.sensing_range * barrier.sensing_range;
    let small = barrier.safe_distance * barrier.safe_distance;
    if s > small && s < big {
        let den = s - small;
        (4.0 * (big - small) * (s - big) / (den * den * den)) * q_ij
    } else {
        V2::zeros()
    }
}

/// The follower's avoidance input −k_a Σ_j ∇_i f^a_ij, summed in the order given (robot-id order).
pub fn avoidance_force(barrier: &Barrier, neighbours: &[V2]) -> V2 {
    let mut sum = V2::zeros();
    for q_ij in neighbours {
        sum += avoidance_gradient(barrier, *q_ij);
    }
    -barrier.k * sum
}

/// eq. (13): ω Jᵀ e_c with e_c = −d/ρ. Jᵀ turns counter-clockwise, so for ω > 0 the follower runs
/// clockwise around the leader.
pub fn circulation(omega: f64, e_c: V2) -> V2 {
    omega * (j_cw().transpose() * e_c)
}

/// Remark 2, in a dimensionally sound form: the centripetal acceleration c·(ω/b)²/ρ toward the
/// leader of the designed circulation speed ω/b at radius ρ.
pub fn centripetal_compensation(gain: f64, omega: f64, b: f64, rho: f64, e_c: V2) -> V2 {
    let speed = omega / b;
    gain * speed * speed / rho * e_c
}

/// eq. (6): the whole follower input, from its own state, the leader's broadcast and its
/// range-sensor view (q_ij of the followers within R_d).
#[allow(clippy::too_many_arguments)]
pub fn follower_control(
    gains: &FollowerGains,
    ring: &Ring,
    barrier: &Barrier,
    q: V2,
    v: V2,
    q_leader: V2,
    v_leader: V2,
    neighbours: &[V2],
) -> ControlTerms {
    let d = q - q_leader;
    let rho = d.norm();
    let tracking = region_force(ring, gains.k1, gains.k2, d);
    let damping = -gains.b * (v - v_leader);
    let avoidance = avoidance_force(barrier, neighbours);
    // On top of the leader e_c is undefined; neither circulation nor compensation applies there.
    let (circ, centripetal) = if rho > 0.0 {
        let e_c = -d / rho;
        (
            circulation(gains.omega, e_c),
            if gains.centripetal != 0.0 {
                centripetal_compensation(gains.centripetal, gains.omega, gains.b, rho, e_c)
            } else {
                V2::zeros()
            },
        )
    } else {
        (V2::zeros(), V2::zeros())
    };
    ControlTerms {
        tracking,
        damping,
        avoidance,
        circulation: circ,
        centripetal,
        u: tracking + damping + avoidance + circ + centripetal,
    }
}

/// Scales `x` down to `|x| ≤ limit` (a no-op without a limit). Returns whether it scaled.
pub fn saturate(x: V2, limit: Option<f64>) -> (V2, bool) {
    match limit {
        Some(m) => {
            let n = x.norm();
            if n > m {
                (x * (m / n), true)
            } else {
                (x, false)
            }
        }
        None => (x, false),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const RING: Ring = Ring {
        r_outer: 60.0,
        r_inner: 20.0,
    };
    const BARRIER: Barrier = Barrier {
        k: 20.0,
        sensing_range: 25.0,
        safe_distance: 10.0,
    };

    fn circle() -> CurveSpec {
        CurveSpec::Circle {
            center: [0.0, 0.0],
            radius: 200.0,
        }
    }

    fn close(a: V2, b: V2, tol: f64) -> bool {
        (a - b).norm() <= tol
    }

    #[test]
    fn j_turns_a_quarter_clockwise() {
        assert_eq!(j_cw() * V2::new(1.0, 0.0), V2::new(0.0, -1.0));
        assert_eq!(j_cw() * V2::new(0.0, 1.0), V2::new(1.0, 0.0));
    }

    #[test]
    fn leader_on_the_circle_feels_only_circulation_and_damping() {
        let g = LeaderGains {
            k: 5e-5,
            b: 5.0,
            omega: 20.0,
        };
        let t = leader_control(&circle(), &g, V2::new(200.0, 0.0), V2::zeros());
        assert_eq!(t.tracking, V2::zeros());
        // At (r, 0) clockwise is straight down.
        assert!(close(t.u, V2::new(0.0, -20.0), 1e-12));
    }

    #[test]
    fn leader_cruise_speed_on_the_curve_is_omega_over_b() {
        // Proposition 2: integrate eq. (14) from rest on the curve; the speed tends to ω/b and
        // the leader stays on C.
        let g = LeaderGains {
            k: 5e-5,
            b: 5.0,
            omega: 20.0,
        };
        let dt = 1e-3;
        let (mut q, mut v) = (V2::new(200.0, 0.0), V2::zeros());
        for _ in 0..20_000 {
            let u = leader_control(&circle(), &g, q, v).u;
            q += v * dt + 0.5 * u * dt * dt;
            v += u * dt;
        }
        assert!(
            (v.norm() - g.omega / g.b).abs() < 1e-3 * g.omega / g.b,
            "speed {}",
            v.norm()
        );
        assert!(
            circle().distance(q) < 0.05,
            "off curve by {}",
            circle().distance(q)
        );
        // Clockwise: v is q turned a quarter clockwise, scaled (z of q × v is −|q||v|).
        assert!(
            close(v / v.norm(), j_cw() * q / q.norm(), 1e-3),
            "leader must circulate clockwise: q {q:?}, v {v:?}"
        );
    }

    #[test]
    fn leader_converges_to_the_offset_orbit_the_equations_predict() {
        // Proposition 1 with the paper's simulation gains and start. On a circular orbit of
        // radius ρ at the cruise speed V = ω/b (Proposition 2) the tracking term alone supplies
        // the centripetal acceleration: 4kρ(ρ² − r²) = V²/ρ, so the leader rides just outside
        // C, by e = ρ − r ≈ V²/(8kr³) = 0.005 cm here. A dropped factor 2 in ∇f² = 2f∇f doubles
        // e, a quartered k quadruples it.
        let g = LeaderGains {
            k: 5e-5,
            b: 5.0,
            omega: 20.0,
        };
        let (r, speed) = (200.0_f64, 20.0 / 5.0);
        let mut rho = r;
        for _ in 0..50 {
            rho = (r * r + speed * speed / (4.0 * g.k * rho * rho)).sqrt();
        }
        let predicted = rho - r;
        assert!((predicted - 0.005).abs() < 1e-4, "{predicted}");
        let dt = 1e-3;
        let (mut q, mut v) = (V2::new(5.0, 3.0), V2::zeros());
        for _ in 0..100_000 {
            let u = leader_control(&circle(), &g, q, v).u;
            q += v * dt + 0.5 * u * dt * dt;
            v += u * dt;
        }
        let offset = q.norm() - r;
        assert!(
            (offset - predicted).abs() < 0.05 * predicted,
            "offset {offset} cm, predicted {predicted} cm"
        );
        assert!(
            (v.norm() - speed).abs() < 1e-3 * speed,
            "speed {}",
            v.norm()
        );
    }

    #[test]
    fn leader_terms_off_the_curve_match_eq_2_by_hand() {
        let g = LeaderGains {
            k: 5e-5,
            b: 5.0,
            omega: 20.0,
        };
        // Outside the circle at (210, 0): f = 210² − 200² = 4100, ∇f = (420, 0),
        // ∇f² = 2·4100·420 = 3 444 000, −k∇f² = −172.2; clockwise there is −y.
        let t = leader_control(&circle(), &g, V2::new(210.0, 0.0), V2::new(1.0, 2.0));
        assert!(close(t.tracking, V2::new(-172.2, 0.0), 1e-9), "{t:?}");
        assert!(close(t.damping, V2::new(-5.0, -10.0), 1e-12), "{t:?}");
        assert!(close(t.circulation, V2::new(0.0, -20.0), 1e-12), "{t:?}");
        assert!(close(t.u, V2::new(-177.2, -30.0), 1e-9), "{t:?}");
        // Inside, at (0, 150): f = −17 500, ∇f = (0, 300), −k·2f∇f = (0, 525) outward; clockwise
        // at the top of the circle is +x.
        let t = leader_control(&circle(), &g, V2::new(0.0, 150.0), V2::zeros());
        assert!(close(t.tracking, V2::new(0.0, 525.0), 1e-9), "{t:?}");
        assert!(close(t.u, V2::new(20.0, 525.0), 1e-9), "{t:?}");
        // Off centre, an ellipse: d = (3, 1) from its centre, a = 4, b = 2: f = 9/16 + 1/4 − 1
        // = −0.1875, ∇f = (6/16, 2/4) = (0.375, 0.5), −k·2f∇f = (11 250, 15 000) for k = 8e4;
        // n = (0.6, 0.8), J n = (0.8, −0.6).
        let e = CurveSpec::Ellipse {
            center: [1.0, 2.0],
            semi_axes: [4.0, 2.0],
        };
        let g = LeaderGains {
            k: 8e4,
            b: 2.0,
            omega: 10.0,
        };
        let t = leader_control(&e, &g, V2::new(4.0, 3.0), V2::new(-1.0, 0.5));
        assert!(
            close(t.tracking, V2::new(11_250.0, 15_000.0), 1e-7),
            "{t:?}"
        );
        assert!(close(t.damping, V2::new(2.0, -1.0), 1e-12), "{t:?}");
        assert!(close(t.circulation, V2::new(8.0, -6.0), 1e-12), "{t:?}");
        assert!(close(t.u, V2::new(11_260.0, 14_993.0), 1e-7), "{t:?}");
        // At the centre ∇f = 0: no direction to circulate, and no tracking either.
        let t = leader_control(
            &circle(),
            &LeaderGains {
                k: 5e-5,
                b: 5.0,
                omega: 20.0,
            },
            V2::zeros(),
            V2::zeros(),
        );
        assert_eq!(t.u, V2::zeros());
    }

    #[test]
    fn negative_omega_circulates_counter_clockwise() {
        let g = LeaderGains {
            k: 5e-5,
            b: 5.0,
            omega: -20.0,
        };
        let t = leader_control(&circle(), &g, V2::new(200.0, 0.0), V2::zeros());
        assert!(close(t.u, V2::new(0.0, 20.0), 1e-12), "{t:?}");
    }

    #[test]
    fn ellipse_gradient_points_outward_and_vanishes_on_the_curve() {
        let e = CurveSpec::Ellipse {
            center: [1.0, 2.0],
            semi_axes: [4.0, 2.0],
        };
        let (f, g) = e.implicit(V2::new(5.0, 2.0));
        assert!(f.abs() < 1e-15);
        assert!(g.x > 0.0 && g.y == 0.0);
        assert!((e.distance(V2::new(7.0, 2.0)) - 2.0).abs() < 1e-9);
        assert!((e.distance(V2::new(1.0, 5.0)) - 1.0).abs() < 1e-9);
        // Off the curve, a = 5, b = 3, d = (4, 1.5): f = 16/25 + 2.25/9 − 1 = −0.11,
        // ∇f = (2·4/25, 2·1.5/9) = (0.32, 1/3).
        let e = CurveSpec::Ellipse {
            center: [-1.0, 0.5],
            semi_axes: [5.0, 3.0],
        };
        let (f, g) = e.implicit(V2::new(3.0, 2.0));
        assert!((f + 0.11).abs() < 1e-12, "{f}");
        assert!(close(g, V2::new(0.32, 1.0 / 3.0), 1e-12), "{g:?}");
    }

    #[test]
    fn ellipse_distance_is_exact_between_the_nodes_of_the_coarse_scan() {
        // q = p(θ) + δ·n̂(θ): on the normal through p(θ), at distance |δ| from the curve (inside,
        // |δ| is below the radius of curvature there). θ lies halfway between two of the 64 scan
        // nodes, where the scan alone is off by about 1e-4 cm: only Newton's step gets it.
        let (a, b) = (4.0, 2.0);
        let e = CurveSpec::Ellipse {
            center: [1.0, -2.0],
            semi_axes: [a, b],
        };
        let node = std::f64::consts::TAU / 64.0;
        // Near θ = π/2 and π a wrong second derivative would send Newton the wrong way.
        for (k, delta) in [
            (3.5, 1.5),
            (3.5, -0.5),
            (16.5, 0.75),
            (16.5, -0.9),
            (20.5, 0.75),
            (31.5, 3.0),
            (45.5, 3.0),
            (60.5, -0.25),
        ] {
            let th: f64 = k * node;
            let p = V2::new(a * th.cos(), b * th.sin());
            let n = V2::new(th.cos() / a, th.sin() / b).normalize();
            let q = e.center() + p + delta * n;
            let d = e.distance(q);
            assert!(
                (d - f64::abs(delta)).abs() < 1e-9,
                "θ = {th}, δ = {delta}: distance {d}"
            );
        }
        // Inside an elongated ellipse on its minor axis the nearest point is the co-vertex
        // (0, ±b): a Newton step from the major axis (θ = 0, a stationary point too) would stay
        // there, 4 cm away. Only the scan finds the right start.
        let long = CurveSpec::Ellipse {
            center: [2.0, 1.0],
            semi_axes: [4.0, 1.0],
        };
        assert!((long.distance(V2::new(2.0, 1.5)) - 0.5).abs() < 1e-9);
        assert!((long.distance(V2::new(2.0, 0.75)) - 0.75).abs() < 1e-9);
        // Just above its major axis, 0.995 below the top at θ = 16.5 nodes and 1.003 above the
        // bottom: two minima 8 mm apart, and a scan with gaps of a third of a radian can start
        // Newton in the wrong one.
        let th = 16.5 * node;
        let n = V2::new(th.cos() / 4.0, th.sin()).normalize();
        let q = long.center() + V2::new(4.0 * th.cos(), th.sin()) - 0.995 * n;
        assert!(
            (long.distance(q) - 0.995).abs() < 1e-9,
            "{}",
            long.distance(q)
        );
        // The circle's distance is exact: | |q − c| − r |.
        let c = CurveSpec::Circle {
            center: [3.0, 4.0],
            radius: 10.0,
        };
        assert!((c.distance(V2::new(3.0 + 9.0, 4.0 + 12.0)) - 5.0).abs() < 1e-12);
        assert!((c.distance(V2::new(6.0, 8.0)) - 5.0).abs() < 1e-12);
    }

    #[test]
    fn region_force_is_zero_in_the_ring_and_points_into_it_outside() {
        let (k1, k2) = (6.0, 6.0);
        assert_eq!(region_force(&RING, k1, k2, V2::new(40.0, 0.0)), V2::zeros());
        assert_eq!(region_force(&RING, k1, k2, V2::new(60.0, 0.0)), V2::zeros());
        assert_eq!(region_force(&RING, k1, k2, V2::new(20.0, 0.0)), V2::zeros());
        // outside r₁: −k₁·4(ρ² − r₁²)d
        let out = region_force(&RING, k1, k2, V2::new(70.0, 0.0));
        assert_eq!(out, V2::new(-6.0 * 4.0 * (4900.0 - 3600.0) * 70.0, 0.0));
        // inside r₂: +k₂·4(r₂² − ρ²)d, pushing away from the leader
        let inn = region_force(&RING, k1, k2, V2::new(0.0, 10.0));
        assert_eq!(inn, V2::new(0.0, 6.0 * 4.0 * (400.0 - 100.0) * 10.0));
    }

    /// Central differences of a potential of q.
    fn gradient(f: impl Fn(V2) -> f64, q: V2) -> V2 {
        let h = 1e-5;
        V2::new(
            (f(q + V2::new(h, 0.0)) - f(q - V2::new(h, 0.0))) / (2.0 * h),
            (f(q + V2::new(0.0, h)) - f(q - V2::new(0.0, h))) / (2.0 * h),
        )
    }

    #[test]
    fn region_force_is_minus_the_gradient_of_eq_7_and_8() {
        // u_r = −k₁∇f₁² − k₂∇f₂², f₁ = ρ² − r₁² outside r₁, f₂ = r₂² − ρ² inside r₂; the
        // gains differ so that a swapped k₁/k₂ shows.
        let (k1, k2) = (6.0, 0.5);
        let potential = |d: V2| {
            let rho2 = d.norm_squared();
            let f1 = if rho2 > 3600.0 { rho2 - 3600.0 } else { 0.0 };
            let f2 = if rho2 < 400.0 { 400.0 - rho2 } else { 0.0 };
            k1 * f1 * f1 + k2 * f2 * f2
        };
        for d in [
            V2::new(42.0, 56.0),
            V2::new(-61.0, 3.0),
            V2::new(-5.0, -12.0),
            V2::new(11.0, 9.0),
            V2::new(0.5, -0.25),
            V2::new(30.0, -40.0),
        ] {
            let want = -gradient(potential, d);
            let got = region_force(&RING, k1, k2, d);
            assert!(
                (got - want).norm() <= 1e-6 * want.norm().max(1.0),
                "d = {d:?}: {got:?} vs {want:?}"
            );
        }
    }

    #[test]
    fn barrier_repels_between_safe_and_sensing_distance_only() {
        assert_eq!(
            avoidance_force(&BARRIER, &[V2::new(30.0, 0.0)]),
            V2::zeros()
        );
        assert_eq!(
            avoidance_force(&BARRIER, &[V2::new(25.0, 0.0)]),
            V2::zeros()
        );
        assert_eq!(avoidance_force(&BARRIER, &[V2::new(5.0, 0.0)]), V2::zeros());
        // At r_d itself the paper leaves the gradient undefined (its denominator is zero);
        // the law gives zero there too rather than an infinite push.
        assert_eq!(avoidance_force(&BARRIER, &[V2::new(6.0, 8.0)]), V2::zeros());
        let f = avoidance_force(&BARRIER, &[V2::new(15.0, 0.0)]);
        // −k_a · 4 (R² − r²)(s − R²)/(s − r²)³ · q_ij
        let s = 225.0;
        let expect = -20.0 * 4.0 * (625.0 - 100.0) * (s - 625.0) / (s - 100.0_f64).powi(3) * 15.0;
        assert!((f.x - expect).abs() < 1e-12 && f.y == 0.0);
        assert!(f.x > 0.0, "pushes i away from j");
        // grows without bound toward r_d
        let near = avoidance_force(&BARRIER, &[V2::new(10.01, 0.0)]).x;
        let far = avoidance_force(&BARRIER, &[V2::new(20.0, 0.0)]).x;
        assert!(near > 1000.0 * far);
    }

    #[test]
    fn avoidance_is_the_gradient_of_eq_10_for_both_robots_of_a_pair() {
        // f^a(q_ij) = (min{0, (|q_ij|² − R_d²)/(|q_ij|² − r_d²)})², eq. (10). Its gradient with
        // respect to q_i is the law's ∇_i f^a; with respect to q_j it is −∇_i f^a (the
        // antisymmetry Proposition 3's proof needs, from Assumption 3). Both by central
        // differences of the potential itself, off the axes.
        let (big, small) = (25.0_f64 * 25.0, 10.0_f64 * 10.0);
        let potential = |q_ij: V2| {
            let s = q_ij.norm_squared();
            let m = ((s - big) / (s - small)).min(0.0);
            m * m
        };
        let q_j = V2::new(-3.0, 7.5);
        for q_ij in [
            V2::new(8.0, -11.0),
            V2::new(-12.0, 5.0),
            V2::new(17.0, 14.0),
            V2::new(0.5, -10.5),
            V2::new(-20.0, -9.0),
        ] {
            let q_i = q_j + q_ij;
            let law = avoidance_gradient(&BARRIER, q_ij);
            let wrt_i = gradient(|x| potential(x - q_j), q_i);
            let wrt_j = gradient(|x| potential(q_i - x), q_j);
            let tol = 1e-6 * law.norm().max(1e-3);
            assert!(
                (law - wrt_i).norm() <= tol,
                "{q_ij:?}: {law:?} vs {wrt_i:?}"
            );
            assert!(
                (law + wrt_j).norm() <= tol,
                "{q_ij:?}: {law:?} vs −{wrt_j:?}"
            );
        }
        // The input sums over the neighbours, in the order given: −k_a Σ_j ∇_i f^a.
        let pair = [V2::new(15.0, 0.0), V2::new(0.0, -12.0)];
        let sum = avoidance_gradient(&BARRIER, pair[0]) + avoidance_gradient(&BARRIER, pair[1]);
        assert!(close(avoidance_force(&BARRIER, &pair), -20.0 * sum, 1e-9));
    }

    #[test]
    fn follower_circulation_runs_clockwise_for_positive_omega() {
        let g = FollowerGains {
            k1: 6.0,
            k2: 6.0,
            b: 2.0,
            omega: 100.0,
            centripetal: 0.0,
        };
        // Follower to the right of the leader: clockwise is straight down.
        let t = follower_control(
            &g,
            &RING,
            &BARRIER,
            V2::new(40.0, 0.0),
            V2::zeros(),
            V2::zeros(),
            V2::zeros(),
            &[],
        );
        assert!(close(t.circulation, V2::new(0.0, -100.0), 1e-12));
        assert_eq!(t.u, t.circulation);
    }

    #[test]
    fn follower_damps_relative_velocity_as_in_eq_6() {
        let g = FollowerGains {
            k1: 6.0,
            k2: 6.0,
            b: 2.0,
            omega: 0.0,
            centripetal: 0.0,
        };
        let t = follower_control(
            &g,
            &RING,
            &BARRIER,
            V2::new(40.0, 0.0),
            V2::new(3.0, 1.0),
            V2::zeros(),
            V2::new(3.0, 1.0),
            &[],
        );
        assert_eq!(t.u, V2::zeros());
    }

    #[test]
    fn centripetal_compensation_points_at_the_leader_with_v_squared_over_rho() {
        // c (ω/b)²/ρ e_c at points all round the leader and at several radii.
        for k in 0..36 {
            let th = k as f64 * 10f64.to_radians();
            for rho in [5.0, 20.0, 37.5, 60.0] {
                let e_c = -V2::new(th.cos(), th.sin());
                let c = centripetal_compensation(0.8, 100.0, 2.5, rho, e_c);
                let want = 0.8 * 40.0 * 40.0 / rho * e_c;
                assert!(close(c, want, 1e-9), "θ = {th}, ρ = {rho}: {c:?}");
            }
        }
    }

    /// A follower around a still leader, started on the designed orbit: radius ρ₀, tangential
    /// speed ω/b. Returns (min ρ, max ρ, laps) over `seconds`.
    fn orbit(centripetal: f64, rho0: f64, seconds: f64) -> (f64, f64, f64) {
        orbit_from(2.5, centripetal, rho0, true, seconds)
    }

    /// As `orbit`, with damping `b`, started on the orbit's speed or at rest.
    fn orbit_from(
        b: f64,
        centripetal: f64,
        rho0: f64,
        moving: bool,
        seconds: f64,
    ) -> (f64, f64, f64) {
        let g = FollowerGains {
            k1: 6.0,
            k2: 6.0,
            b,
            omega: 100.0,
            centripetal,
        };
        let dt = 1e-4;
        // Clockwise for ω > 0: at (ρ₀, 0) the follower moves −y.
        let v0 = if moving { -g.omega / g.b } else { 0.0 };
        let (mut q, mut v) = (V2::new(rho0, 0.0), V2::new(0.0, v0));
        // ρ's range over the second half of the run, turns over all of it.
        let (mut lo, mut hi, mut angle, mut last) = (f64::INFINITY, 0.0_f64, 0.0, 0.0_f64);
        let steps = (seconds / dt) as usize;
        for k in 0..steps {
            let u = follower_control(&g, &RING, &BARRIER, q, v, V2::zeros(), V2::zeros(), &[]).u;
            q += v * dt + 0.5 * u * dt * dt;
            v += u * dt;
            if k >= steps / 2 {
                lo = lo.min(q.norm());
                hi = hi.max(q.norm());
            }
            let a = q.y.atan2(q.x);
            let mut step = a - last;
            if step > std::f64::consts::PI {
                step -= std::f64::consts::TAU;
            } else if step < -std::f64::consts::PI {
                step += std::f64::consts::TAU;
            }
            angle += step;
            last = a;
        }
        (lo, hi, angle / std::f64::consts::TAU)
    }

    #[test]
    fn centripetal_compensation_holds_the_designed_orbit_for_whole_laps() {
        // With c = 1, (ω/b)²/ρ is exactly the centripetal acceleration of the designed orbit
        // (speed ω/b, radius ρ): the follower stays on it, lap after lap, clockwise for ω > 0.
        // At 40 cm/s on ρ = 40 cm a lap takes 2π s.
        let (lo, hi, laps) = orbit(1.0, 40.0, 20.0);
        assert!(lo > 39.9 && hi < 40.1, "ρ in [{lo}, {hi}]");
        assert!(
            (laps + 20.0 / std::f64::consts::TAU).abs() < 0.01,
            "{laps} laps"
        );
        // Without it nothing inside the ring supplies that acceleration: the follower drifts out
        // to r₁, where the region force takes over (Remark 3).
        let (_, hi, _) = orbit(0.0, 40.0, 20.0);
        assert!(hi > 60.0, "without compensation ρ reaches only {hi}");
        // Over-compensated it spirals in to r₂.
        let (lo, _, _) = orbit(2.0, 40.0, 20.0);
        assert!(lo < 20.0, "over-compensated ρ stays above {lo}");
    }

    #[test]
    fn with_compensation_a_follower_keeps_the_radius_where_it_reached_its_speed() {
        // What Remark 2's term does here: every radius is an orbit (the term cancels the
        // centripetal acceleration of speed ω/b exactly), so a follower keeps the radius it
        // has when its speed relative to the leader reaches ω/b. Spinning up from rest it is
        // slower than that, the term pulls harder than its orbit needs, and it spirals in: the
        // more, the smaller b (slower spin-up, stronger pull (ω/b)²). So radii depend on b_fi
        // through the transient and the start, not by design (from rest at 45 cm: 27.2 cm for
        // b = 1.75, 44.4 cm for b = 4.75); without the term every follower ends on r₁ whatever
        // its b.
        let (lo_soft, hi_soft, _) = orbit_from(1.75, 1.0, 45.0, false, 40.0);
        let (lo_stiff, hi_stiff, _) = orbit_from(4.75, 1.0, 45.0, false, 40.0);
        assert!(
            hi_soft < 35.0 && lo_soft > 20.0,
            "b = 1.75: ρ in [{lo_soft}, {hi_soft}]"
        );
        assert!(
            lo_stiff > 40.0 && hi_stiff < 45.0,
            "b = 4.75: ρ in [{lo_stiff}, {hi_stiff}]"
        );
        // Once at speed it stays: over the second half of a run from the orbit's speed, ρ moves
        // by under a millimetre.
        let (lo, hi, _) = orbit_from(4.75, 1.0, 44.0, true, 20.0);
        assert!(hi - lo < 0.1, "ρ in [{lo}, {hi}]");
        for b in [1.75, 4.75] {
            let (_, hi, _) = orbit_from(b, 0.0, 45.0, false, 40.0);
            assert!(
                hi > 60.0,
                "b = {b} without compensation stays below r₁: {hi}"
            );
        }
    }

    #[test]
    fn the_centripetal_term_is_part_of_the_follower_input() {
        // At d = (40, 0) at rest: circulation (0, −100); compensation (ω/b)²/ρ = 40²/40 = 40
        // toward the leader, (−40, 0); no other term acts.
        let g = FollowerGains {
            k1: 6.0,
            k2: 6.0,
            b: 2.5,
            omega: 100.0,
            centripetal: 1.0,
        };
        let t = follower_control(
            &g,
            &RING,
            &BARRIER,
            V2::new(41.0, 2.0),
            V2::new(0.5, 0.5),
            V2::new(1.0, 2.0),
            V2::new(0.5, 0.5),
            &[],
        );
        assert!(close(t.centripetal, V2::new(-40.0, 0.0), 1e-12), "{t:?}");
        assert!(close(t.u, V2::new(-40.0, -100.0), 1e-12), "{t:?}");
        let off = follower_control(
            &FollowerGains {
                centripetal: 0.0,
                ..g
            },
            &RING,
            &BARRIER,
            V2::new(41.0, 2.0),
            V2::new(0.5, 0.5),
            V2::new(1.0, 2.0),
            V2::new(0.5, 0.5),
            &[],
        );
        assert_eq!(off.centripetal, V2::zeros());
        assert!(close(t.u - off.u, V2::new(-40.0, 0.0), 1e-12));
    }

    #[test]
    fn every_term_of_eq_6_enters_the_follower_input() {
        // Outside r₁ at d = (70, 0), moving, with a neighbour 15 cm away: each term by hand.
        let g = FollowerGains {
            k1: 1e-3,
            k2: 6.0,
            b: 2.0,
            omega: 10.0,
            centripetal: 0.5,
        };
        let t = follower_control(
            &g,
            &RING,
            &BARRIER,
            V2::new(70.0, 0.0),
            V2::new(1.0, -3.0),
            V2::zeros(),
            V2::new(0.5, 0.0),
            &[V2::new(0.0, 15.0)],
        );
        let region = V2::new(-1e-3 * 4.0 * 1300.0 * 70.0, 0.0);
        let damping = V2::new(-1.0, 6.0);
        let s = 225.0;
        let avoid = V2::new(
            0.0,
            -20.0 * 4.0 * 525.0 * (s - 625.0) / (s - 100.0_f64).powi(3) * 15.0,
        );
        let circ = V2::new(0.0, -10.0);
        let comp = V2::new(-0.5 * 25.0 / 70.0, 0.0);
        assert!(close(t.tracking, region, 1e-9), "{t:?}");
        assert!(close(t.damping, damping, 1e-12), "{t:?}");
        assert!(close(t.avoidance, avoid, 1e-9), "{t:?}");
        assert!(close(t.circulation, circ, 1e-12), "{t:?}");
        assert!(close(t.centripetal, comp, 1e-12), "{t:?}");
        assert!(
            close(t.u, region + damping + avoid + circ + comp, 1e-9),
            "{t:?}"
        );
        // On top of the leader e_c is undefined: neither circulation nor compensation.
        let on = follower_control(
            &g,
            &RING,
            &BARRIER,
            V2::new(3.0, 4.0),
            V2::zeros(),
            V2::new(3.0, 4.0),
            V2::zeros(),
            &[],
        );
        assert_eq!((on.circulation, on.centripetal), (V2::zeros(), V2::zeros()));
    }

    #[test]
    fn follower_settles_in_the_ring_around_a_still_leader_and_laps_it() {
        // Propositions 3 and 5 with the experiment's gains: a stationary leader, one follower
        // starting outside the ring. It enters the ring and then goes round the leader
        // counter-clockwise (ω < 0), whole laps of unwrapped angle, not a sign of a sum.
        let g = FollowerGains {
            k1: 5e-5,
            k2: 5e-5,
            b: 0.75,
            omega: -1.5,
            centripetal: 0.0,
        };
        let ring = Ring {
            r_outer: 40.0,
            r_inner: 20.0,
        };
        let dt = 1e-3;
        let (mut q, mut v) = (V2::new(90.0, 10.0), V2::zeros());
        let (mut angle, mut last) = (0.0, q.y.atan2(q.x));
        let (mut lo, mut hi) = (f64::INFINITY, 0.0_f64);
        for k in 0..300_000 {
            let u = follower_control(&g, &ring, &BARRIER, q, v, V2::zeros(), V2::zeros(), &[]).u;
            q += v * dt + 0.5 * u * dt * dt;
            v += u * dt;
            if k >= 200_000 {
                let a = q.y.atan2(q.x);
                let step = (a - last + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                    - std::f64::consts::PI;
                angle += step;
                lo = lo.min(q.norm());
                hi = hi.max(q.norm());
            }
            last = q.y.atan2(q.x);
        }
        assert!(lo >= 20.0 - 0.5 && hi <= 40.0 + 0.5, "ρ in [{lo}, {hi}]");
        // 100 s at |ω|/b = 2 cm/s near ρ ≈ 40 cm: about 100·2/(2π·40) ≈ 0.8 laps.
        let laps = angle / std::f64::consts::TAU;
        let designed = 100.0 * 2.0 / (std::f64::consts::TAU * hi);
        assert!(
            laps > 0.0 && (laps - designed).abs() < 0.25 * designed,
            "{laps} laps, designed {designed}"
        );
    }

    #[test]
    fn saturation_scales_but_keeps_direction() {
        let (u, hit) = saturate(V2::new(3000.0, 4000.0), Some(1000.0));
        assert!(hit);
        assert!(close(u, V2::new(600.0, 800.0), 1e-9));
        let (u, hit) = saturate(V2::new(3.0, 4.0), Some(1000.0));
        assert!(!hit && u == V2::new(3.0, 4.0));
        // At the limit exactly nothing is scaled, and it is not reported as saturated.
        assert_eq!(
            saturate(V2::new(3.0, 4.0), Some(5.0)),
            (V2::new(3.0, 4.0), false)
        );
        assert_eq!(saturate(V2::new(1e9, 0.0), None).0, V2::new(1e9, 0.0));
    }
}
