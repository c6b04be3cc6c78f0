//! The station's `mission` to the leader, both ways: the curve and gains that only the leader may
//! know (Assumption 1), as the station encodes them and as the leader checks them.

use crate::control::{CurveSpec, LeaderGains};
use crate::messages::{curve_kind, Mission};

/// The mission as the leader's control law needs it, checked: a mission from another process is
/// untrusted input.
pub fn mission_to_law(m: &Mission) -> Result<(CurveSpec, LeaderGains), String> {
    let numbers = [
        m.center[0],
        m.center[1],
        m.semi_axes[0],
        m.semi_axes[1],
        m.k,
        m.b,
        m.omega,
    ];
    if !numbers.iter().all(|x| x.is_finite()) {
        return Err("mission carries a non-finite number".into());
    }
    if !(m.semi_axes[0] > 0.0 && m.semi_axes[1] > 0.0 && m.k > 0.0 && m.b > 0.0) {
        return Err("mission has a non-positive size or gain".into());
    }
    let curve = match m.kind {
        curve_kind::CIRCLE => CurveSpec::Circle {
            center: m.center,
            radius: m.semi_axes[0],
        },
        curve_kind::ELLIPSE => CurveSpec::Ellipse {
            center: m.center,
            semi_axes: m.semi_axes,
        },
        k => return Err(format!("mission has unknown curve kind {k}")),
    };
    Ok((
        curve,
        LeaderGains {
            k: m.k,
            b: m.b,
            omega: m.omega,
        },
    ))
}

/// The mission the station sends for a curve and gains.
pub fn mission_of(curve: &CurveSpec, gains: &LeaderGains) -> Mission {
    let (kind, center, semi_axes) = match *curve {
        CurveSpec::Circle { center, radius } => (curve_kind::CIRCLE, center, [radius, radius]),
        CurveSpec::Ellipse { center, semi_axes } => (curve_kind::ELLIPSE, center, semi_axes),
    };
    Mission {
        center,
        semi_axes,
        k: gains.k,
        b: gains.b,
        omega: gains.omega,
        kind,
        _pad: 0,
    }
}
