//! The paper's control laws as pure functions (Lin, Sanchez-Porras & Liu 2015, eq. 2–13).
//! Conventions (DESIGN.md): cm and s, x right, y up, positive ω circulates clockwise,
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
/// The paper's R_θ with θ = ∓π/2 on either side of C, applied to e' = ∇f²/|∇f²| = sign(f)·n,
/// gives ω J n on both sides (the two sign switches cancel), so this form is also defined on C.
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
/// paper's gradient is zero too (DESIGN.md: a fast approach can pass the barrier; it is measured).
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

/// z-component of r × v: negative when the motion around the origin of r is clockwise.
pub fn cross_z(r: V2, v: V2) -> f64 {
    r.x * v.y - r.y * v.x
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
        assert!(cross_z(q, v) < 0.0, "leader must circulate clockwise");
    }

    #[test]
    fn leader_converges_to_the_curve_from_near_the_centre() {
        // Proposition 1, with the paper's simulation gains and start.
        let g = LeaderGains {
            k: 5e-5,
            b: 5.0,
            omega: 20.0,
        };
        let dt = 1e-3;
        let (mut q, mut v) = (V2::new(5.0, 3.0), V2::zeros());
        for _ in 0..100_000 {
            let u = leader_control(&circle(), &g, q, v).u;
            q += v * dt + 0.5 * u * dt * dt;
            v += u * dt;
        }
        assert!(circle().distance(q) < 0.5);
    }

    #[test]
    fn negative_omega_circulates_counter_clockwise() {
        let g = LeaderGains {
            k: 5e-5,
            b: 5.0,
            omega: -20.0,
        };
        let t = leader_control(&circle(), &g, V2::new(200.0, 0.0), V2::zeros());
        assert!(t.u.y > 0.0);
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
        // antisymmetric, as the bidirectional sensing of Assumption 3 needs
        let q = V2::new(8.0, -11.0);
        assert_eq!(
            avoidance_gradient(&BARRIER, q),
            -avoidance_gradient(&BARRIER, -q)
        );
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
    fn centripetal_compensation_holds_a_circular_orbit() {
        // With compensation c = 1 the designed orbit is a circle at ρ; its centripetal
        // acceleration (ω/b)²/ρ points at the leader.
        let e_c = V2::new(-1.0, 0.0);
        let c = centripetal_compensation(1.0, 100.0, 2.5, 40.0, e_c);
        assert!(close(c, V2::new(-(40.0 * 40.0) / 40.0, 0.0), 1e-12));
    }

    #[test]
    fn follower_settles_in_the_ring_around_a_still_leader() {
        // Proposition 3 + 5: a stationary leader, one follower starting outside the ring.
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
        let mut signed_area = 0.0;
        for k in 0..300_000 {
            let u = follower_control(&g, &ring, &BARRIER, q, v, V2::zeros(), V2::zeros(), &[]).u;
            q += v * dt + 0.5 * u * dt * dt;
            v += u * dt;
            if k > 200_000 {
                signed_area += cross_z(q, v);
            }
        }
        let rho = q.norm();
        assert!((20.0 - 0.5..=40.0 + 0.5).contains(&rho), "rho {rho}");
        assert!(
            signed_area > 0.0,
            "negative ω must circulate counter-clockwise"
        );
    }

    #[test]
    fn saturation_scales_but_keeps_direction() {
        let (u, hit) = saturate(V2::new(3000.0, 4000.0), Some(1000.0));
        assert!(hit);
        assert!(close(u, V2::new(600.0, 800.0), 1e-9));
        let (u, hit) = saturate(V2::new(3.0, 4.0), Some(1000.0));
        assert!(!hit && u == V2::new(3.0, 4.0));
        assert_eq!(saturate(V2::new(1e9, 0.0), None).0, V2::new(1e9, 0.0));
    }
}
