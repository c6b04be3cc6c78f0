//! Reading `trajectory.csv` back: one row per robot per logged step.

use std::path::Path;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Row {
    pub t: f64,
    pub robot: usize,
    pub q: [f64; 2],
    pub v: [f64; 2],
    pub u: [f64; 2],
    pub status: u32,
}

/// All rows of a run, grouped by logged step: `steps[k][robot]`.
#[derive(Debug, Clone, Default)]
pub struct Trajectory {
    pub steps: Vec<Vec<Row>>,
}

#[derive(Debug, thiserror::Error)]
pub enum TrajectoryError {
    #[error("cannot read {path}")]
    Read {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{path} line {line}: {message}")]
    Bad {
        path: String,
        line: usize,
        message: String,
    },
}

impl Trajectory {
    pub fn load(path: &Path) -> Result<Self, TrajectoryError> {
        let p = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| TrajectoryError::Read {
            path: p.clone(),
            source,
        })?;
        Self::parse(&text, &p)
    }

    pub fn parse(text: &str, path: &str) -> Result<Self, TrajectoryError> {
        let bad = |line: usize, message: String| TrajectoryError::Bad {
            path: path.to_string(),
            line,
            message,
        };
        let mut lines = text.lines().enumerate();
        match lines.next() {
            Some((_, h)) if h.starts_with("t,robot,x,y,vx,vy,ux,uy") => {}
            _ => return Err(bad(1, "missing header t,robot,x,y,vx,vy,ux,uy".into())),
        }
        let mut steps: Vec<Vec<Row>> = vec![];
        for (i, line) in lines {
            let f: Vec<&str> = line.split(',').collect();
            if f.len() < 8 {
                return Err(bad(
                    i + 1,
                    format!("{} fields, expected at least 8", f.len()),
                ));
            }
            let num = |k: usize| -> Result<f64, TrajectoryError> {
                f[k].parse::<f64>()
                    .map_err(|e| bad(i + 1, format!("field {k} \"{}\": {e}", f[k])))
            };
            let robot = f[1]
                .parse::<usize>()
                .map_err(|e| bad(i + 1, format!("robot \"{}\": {e}", f[1])))?;
            let row = Row {
                t: num(0)?,
                robot,
                q: [num(2)?, num(3)?],
                v: [num(4)?, num(5)?],
                u: [num(6)?, num(7)?],
                status: f.get(8).and_then(|s| s.parse().ok()).unwrap_or(0),
            };
            if robot == 0 {
                steps.push(vec![]);
            }
            match steps.last_mut() {
                Some(s) if s.len() == robot => s.push(row),
                _ => return Err(bad(i + 1, format!("robot {robot} out of order"))),
            }
        }
        Ok(Trajectory { steps })
    }

    pub fn robots(&self) -> usize {
        self.steps.first().map_or(0, Vec::len)
    }
}
