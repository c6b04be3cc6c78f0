//! An independent single-process implementation of the sampled-data loop (docs/design.md), written from
//! the paper's equations (Lin, Sanchez-Porras & Liu 2015, eq. 1–13) with its own vector
//! arithmetic. It shares no code with `common::control`: it reads the scenario's numbers and
//! nothing else, so a wrong law in `common` makes the fleet differ from it.
//!
//! Contract: with a perfect camera the fleet in lockstep equals this loop, u_k = law(state_k) for
//! every robot, then the zero-order-hold step (`lockstep_matches_sampled_data_loop`).
//!
//! The expressions follow the equations term by term in the order the paper writes them. Where
//! two roundings of the same real number are possible, the one that equals the paper's
//! expression is used (e.g. cos(±π/2) = 0 exactly, as θ only takes those two values); that keeps
//! the two implementations within 1e-6 cm of each other over the test's run, and any difference
//! in a law far outside it.

use common::control::CurveSpec;
use common::scenario::Scenario;
use common::trajectory::{Row, Trajectory};

type P = [f64; 2];

fn add(a: P, b: P) -> P {
    [a[0] + b[0], a[1] + b[1]]
}

fn sub(a: P, b: P) -> P {
    [a[0] - b[0], a[1] - b[1]]
}

fn scale(k: f64, a: P) -> P {
    [k * a[0], k * a[1]]
}

fn dot(a: P, b: P) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}

fn length(a: P) -> f64 {
    dot(a, a).sqrt()
}

/// eq. (4): R_θ = [[cos θ, sin θ], [−sin θ, cos θ]], for θ = ±π/2 (eq. 5), the only angles the
/// paper uses; cos θ = 0 and sin θ = ±1 exactly.
fn rotate(theta_is_plus_half_pi: bool, e: P) -> P {
    let (c, s) = if theta_is_plus_half_pi {
        (0.0, 1.0)
    } else {
        (0.0, -1.0)
    };
    [c * e[0] + s * e[1], -s * e[0] + c * e[1]]
}

/// The curve's implicit function f and its gradient ∇f, from the scenario's numbers.
#[derive(Debug, Clone, Copy)]
pub enum Curve {
    /// f = (x − cx)² + (y − cy)² − r² (the paper's Section 4 form).
    Circle { c: P, r: f64 },
    /// f = ((x − cx)/a)² + ((y − cy)/b)² − 1.
    Ellipse { c: P, a: f64, b: f64 },
}

impl Curve {
    pub fn of(spec: &CurveSpec) -> Self {
        match *spec {
            CurveSpec::Circle { center, radius } => Curve::Circle {
                c: center,
                r: radius,
            },
            CurveSpec::Ellipse { center, semi_axes } => Curve::Ellipse {
                c: center,
                a: semi_axes[0],
                b: semi_axes[1],
            },
        }
    }

    pub fn f_and_gradient(&self, q: P) -> (f64, P) {
        match *self {
            Curve::Circle { c, r } => {
                let (dx, dy) = (q[0] - c[0], q[1] - c[1]);
                (dx * dx + dy * dy - r * r, [2.0 * dx, 2.0 * dy])
            }
            Curve::Ellipse { c, a, b } => {
                let (dx, dy) = (q[0] - c[0], q[1] - c[1]);
                let (a2, b2) = (a * a, b * b);
                (
                    dx * dx / a2 + dy * dy / b2 - 1.0,
                    [2.0 * dx / a2, 2.0 * dy / b2],
                )
            }
        }
    }
}

#[derive(Debug, Clone, Copy)]
pub struct LeaderLaw {
    pub curve: Curve,
    pub k: f64,
    pub b: f64,
    pub omega: f64,
}

impl LeaderLaw {
    /// eq. (2): u_ℓ = −k_ℓ ∇f² − b_ℓ v_ℓ + u_c, with ∇(f²) = 2 f ∇f.
    pub fn u(&self, q: P, v: P) -> P {
        let (f, grad_f) = self.curve.f_and_gradient(q);
        let grad_f_squared = scale(2.0 * f, grad_f);
        let u_t = scale(-self.k, grad_f_squared);
        let u_d = scale(self.b, v);
        add(sub(u_t, u_d), self.circulation(f, grad_f))
    }

    /// eq. (3)–(5): u_c = ω R_θ e′, θ = −π/2 where f > 0 and π/2 otherwise, e′ the unit vector
    /// towards decreasing f² (the paper's words; its formula ∇f²/|∇f²| points the other way and
    /// would turn ω > 0 counter-clockwise, against its own Figs. 5–6: docs/deviations.md). On C
    /// (f = 0) the paper takes e′ at a point q_p next to q on its normal, inside, where f < 0:
    /// the direction is ∇f/|∇f| there as at q.
    pub fn circulation(&self, f: f64, grad_f: P) -> P {
        let n = length(grad_f);
        if n == 0.0 {
            // Only at the centre of the curve, where f² has no descent direction.
            return [0.0, 0.0];
        }
        let unit = [grad_f[0] / n, grad_f[1] / n];
        let towards_decreasing_f2 = if f > 0.0 { scale(-1.0, unit) } else { unit };
        scale(self.omega, rotate(f <= 0.0, towards_decreasing_f2))
    }
}

#[derive(Debug, Clone, Copy)]
pub struct FollowerLaw {
    pub k1: f64,
    pub k2: f64,
    pub b: f64,
    pub omega: f64,
    /// Remark 2's compensation gain c (docs/deviations.md: c (ω/b)²/ρ e_c).
    pub c: f64,
    pub r1: f64,
    pub r2: f64,
    pub k_a: f64,
    pub big_r_d: f64,
    pub r_d: f64,
}

impl FollowerLaw {
    /// eq. (7)–(8) and their gradients: ∇f₁² = 2 f₁ ∇f₁ = 2 f₁ · 2 q_iℓ outside r₁,
    /// ∇f₂² = 2 f₂ · (−2 q_iℓ) inside r₂, zero between (|q_iℓ| > r₁ ⇔ |q_iℓ|² > r₁²).
    pub fn region(&self, d: P) -> P {
        let rho2 = dot(d, d);
        let grad_f1_squared = if rho2 > self.r1 * self.r1 {
            let f1 = rho2 - self.r1 * self.r1;
            scale(2.0 * f1, scale(2.0, d))
        } else {
            [0.0, 0.0]
        };
        let grad_f2_squared = if rho2 < self.r2 * self.r2 {
            let f2 = self.r2 * self.r2 - rho2;
            scale(2.0 * f2, scale(-2.0, d))
        } else {
            [0.0, 0.0]
        };
        sub(
            scale(-self.k1, grad_f1_squared),
            scale(self.k2, grad_f2_squared),
        )
    }

    /// The gradient of eq. (10) as the paper prints it, for R_d > |q_ij| > r_d; zero elsewhere
    /// (the paper's own value inside r_d, docs/design.md).
    pub fn avoidance_gradient(&self, q_ij: P) -> P {
        let s = dot(q_ij, q_ij);
        let (big, small) = (self.big_r_d * self.big_r_d, self.r_d * self.r_d);
        if s < big && s > small {
            let cube = (s - small) * (s - small) * (s - small);
            scale(4.0 * (big - small) * (s - big) / cube, q_ij)
        } else {
            [0.0, 0.0]
        }
    }

    /// eq. (6), (9), (13) and Remark 2's compensation.
    pub fn u(&self, q: P, v: P, q_l: P, v_l: P, neighbours: &[P]) -> P {
        let d = sub(q, q_l);
        let region = self.region(d);
        let damping = scale(self.b, sub(v, v_l));
        let mut sum = [0.0, 0.0];
        for q_ij in neighbours {
            sum = add(sum, self.avoidance_gradient(*q_ij));
        }
        let u_a = scale(-self.k_a, sum);
        let rho = length(d);
        let (u_c, compensation) = if rho > 0.0 {
            let e_c = [-d[0] / rho, -d[1] / rho];
            // eq. (13) with θ = −π/2: the sense the paper's Figs. 6 and 10 show (ω_f > 0
            // clockwise, ω_f < 0 counter-clockwise).
            let u_c = scale(self.omega, rotate(false, e_c));
            let speed = self.omega / self.b;
            let comp = if self.c != 0.0 {
                scale(self.c * speed * speed / rho, e_c)
            } else {
                [0.0, 0.0]
            };
            (u_c, comp)
        } else {
            ([0.0, 0.0], [0.0, 0.0])
        };
        add(add(add(sub(region, damping), u_a), u_c), compensation)
    }
}

/// Scales x down to |x| ≤ m.
fn limit(x: P, m: Option<f64>) -> P {
    match m {
        Some(m) if length(x) > m => scale(m / length(x), x),
        _ => x,
    }
}

/// The loop's numbers, read from the scenario once.
pub struct Params {
    pub dt: f64,
    pub ticks: u64,
    pub log_every: u64,
    pub u_max: Option<f64>,
    pub v_max: Option<f64>,
    pub leader: LeaderLaw,
    pub leader_start: P,
    pub followers: Vec<(FollowerLaw, P)>,
}

impl Params {
    pub fn of(s: &Scenario) -> Self {
        let rate = s.plant.rate_hz as f64;
        Params {
            dt: 1.0 / rate,
            ticks: (s.duration * rate).round() as u64,
            log_every: ((s.trajectory_interval * rate).round() as u64).max(1),
            u_max: s.plant.u_max,
            v_max: s.plant.v_max,
            leader: LeaderLaw {
                curve: Curve::of(&s.curve),
                k: s.leader.k,
                b: s.leader.b,
                omega: s.leader.omega,
            },
            leader_start: s.leader_start,
            followers: s
                .followers
                .iter()
                .map(|f| {
                    (
                        FollowerLaw {
                            k1: f.gains.k1,
                            k2: f.gains.k2,
                            b: f.gains.b,
                            omega: f.gains.omega,
                            c: f.gains.centripetal,
                            r1: s.ring.r_outer,
                            r2: s.ring.r_inner,
                            k_a: s.barrier.k,
                            big_r_d: s.barrier.sensing_range,
                            r_d: s.barrier.safe_distance,
                        },
                        f.start,
                    )
                })
                .collect(),
        }
    }
}

pub fn run(s: &Scenario) -> Trajectory {
    run_params(&Params::of(s))
}

pub fn run_params(p: &Params) -> Trajectory {
    let n = p.followers.len() + 1;
    let dt = p.dt;
    let mut q: Vec<P> = std::iter::once(p.leader_start)
        .chain(p.followers.iter().map(|f| f.1))
        .collect();
    let mut v = vec![[0.0, 0.0]; n];
    let mut u = vec![[0.0, 0.0]; n];
    let sensing = p.followers.first().map_or(0.0, |f| f.0.big_r_d);
    let mut steps = vec![];
    for k in 0..=p.ticks {
        if k < p.ticks {
            u[0] = p.leader.u(q[0], v[0]);
            for i in 1..n {
                // Assumption 3: each follower senses the followers within R_d.
                let neighbours: Vec<P> = (1..n)
                    .filter(|&j| j != i)
                    .map(|j| sub(q[i], q[j]))
                    .filter(|d| dot(*d, *d) < sensing * sensing)
                    .collect();
                u[i] = p.followers[i - 1].0.u(q[i], v[i], q[0], v[0], &neighbours);
            }
            for ui in u.iter_mut() {
                *ui = limit(*ui, p.u_max);
            }
        }
        if k % p.log_every == 0 {
            steps.push(
                (0..n)
                    .map(|i| Row {
                        t: k as f64 * dt,
                        robot: i,
                        q: q[i],
                        v: v[i],
                        u: u[i],
                        status: 0,
                    })
                    .collect(),
            );
        }
        if k == p.ticks {
            break;
        }
        // eq. (1) under a zero-order hold: exact for constant u over the tick.
        for i in 0..n {
            let step = add(scale(dt, v[i]), scale(dt, scale(dt, scale(0.5, u[i]))));
            q[i] = add(q[i], step);
            v[i] = limit(add(v[i], scale(dt, u[i])), p.v_max);
        }
    }
    Trajectory { steps }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn follower() -> FollowerLaw {
        FollowerLaw {
            k1: 6.0,
            k2: 6.0,
            b: 2.0,
            omega: 100.0,
            c: 0.0,
            r1: 60.0,
            r2: 20.0,
            k_a: 20.0,
            big_r_d: 25.0,
            r_d: 10.0,
        }
    }

    #[test]
    fn the_reference_leader_circulates_clockwise_for_positive_omega() {
        let l = LeaderLaw {
            curve: Curve::Circle {
                c: [0.0, 0.0],
                r: 200.0,
            },
            k: 5e-5,
            b: 5.0,
            omega: 20.0,
        };
        // At (r, 0) on the circle clockwise is −y; just outside and just inside too.
        assert_eq!(l.u([200.0, 0.0], [0.0, 0.0]), [0.0, -20.0]);
        assert_eq!(l.circulation(1.0, [400.0, 0.0]), [0.0, -20.0]);
        assert_eq!(l.circulation(-1.0, [400.0, 0.0]), [0.0, -20.0]);
    }

    #[test]
    fn the_reference_follower_region_pulls_in_from_outside_and_out_from_inside() {
        let f = follower();
        // ρ = 70: −k₁ · 4 (ρ² − r₁²) d = −6 · 4 · 1300 · 70
        assert_eq!(f.region([70.0, 0.0]), [-6.0 * 4.0 * 1300.0 * 70.0, 0.0]);
        // ρ = 10: +k₂ · 4 (r₂² − ρ²) d = 6 · 4 · 300 · 10
        assert_eq!(f.region([0.0, 10.0]), [0.0, 6.0 * 4.0 * 300.0 * 10.0]);
        assert_eq!(f.region([40.0, 0.0]), [0.0, 0.0]);
    }

    #[test]
    fn the_reference_follower_circulates_clockwise_for_positive_omega() {
        let f = follower();
        // To the right of the leader clockwise is −y.
        assert_eq!(
            f.u([40.0, 0.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0], &[]),
            [0.0, -100.0]
        );
    }
}
