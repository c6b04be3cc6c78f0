//! An independent single-process implementation of DESIGN.md's sampled-data loop, built only
//! from `common`'s control laws: u_k = controller(state_k) for every robot, then the
//! zero-order-hold step. With a perfect camera the fleet in lockstep must equal it.

use common::control::{follower_control, leader_control, V2};
use common::scenario::Scenario;
use common::trajectory::{Row, Trajectory};

fn limit(x: V2, m: Option<f64>) -> V2 {
    match m {
        Some(m) if x.norm() > m => x * (m / x.norm()),
        _ => x,
    }
}

pub fn run(s: &Scenario) -> Trajectory {
    let n = s.robot_count();
    let dt = 1.0 / s.plant.rate_hz as f64;
    let mut q: Vec<V2> = std::iter::once(s.leader_start)
        .chain(s.followers.iter().map(|f| f.start))
        .map(|p| V2::new(p[0], p[1]))
        .collect();
    let mut v = vec![V2::zeros(); n];
    let every = (s.trajectory_interval * s.plant.rate_hz as f64).round() as u64;
    let total = (s.duration * s.plant.rate_hz as f64).round() as u64;
    let r2 = s.barrier.sensing_range * s.barrier.sensing_range;
    let mut steps = vec![];
    let mut u = vec![V2::zeros(); n];
    for k in 0..=total {
        if k < total {
            u[0] = leader_control(&s.curve, &s.leader, q[0], v[0]).u;
            for i in 1..n {
                let neighbours: Vec<V2> = (1..n)
                    .filter(|&j| j != i)
                    .map(|j| q[i] - q[j])
                    .filter(|d| d.norm_squared() < r2)
                    .collect();
                let g = &s.followers[i - 1].gains;
                u[i] =
                    follower_control(g, &s.ring, &s.barrier, q[i], v[i], q[0], v[0], &neighbours).u;
            }
            for ui in u.iter_mut() {
                *ui = limit(*ui, s.plant.u_max);
            }
        }
        if k % every == 0 {
            steps.push(
                (0..n)
                    .map(|i| Row {
                        t: k as f64 * dt,
                        robot: i,
                        q: [q[i].x, q[i].y],
                        v: [v[i].x, v[i].y],
                        u: [u[i].x, u[i].y],
                        status: 0,
                    })
                    .collect(),
            );
        }
        if k == total {
            break;
        }
        for i in 0..n {
            q[i] += v[i] * dt + 0.5 * u[i] * dt * dt;
            v[i] = limit(v[i] + u[i] * dt, s.plant.v_max);
        }
    }
    Trajectory { steps }
}
