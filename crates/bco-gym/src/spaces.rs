//! Gymnasium's spaces as bco's.

use bco_envs::{EnvError, Space};
use pyo3::prelude::*;

use crate::error::{foreign, repr, unusable};

/// A Gymnasium space as a bco [`Space`], or an error naming the space bco cannot take.
pub(crate) fn space_of(id: &str, role: &str, space: &Bound<'_, PyAny>) -> Result<Space, EnvError> {
    let err = |e| foreign(id, e);
    let py = space.py();
    let spaces = py.import("gymnasium.spaces").map_err(err)?;
    let unsupported = |why: String| unusable(id, why);
    let describe = || repr(space);
    if space
        .is_instance(&spaces.getattr("Discrete").map_err(err)?)
        .map_err(err)?
    {
        let n: usize = space.getattr("n").and_then(|n| n.extract()).map_err(err)?;
        let start: i64 = space
            .getattr("start")
            .and_then(|s| s.extract())
            .map_err(err)?;
        if start != 0 {
            return Err(unsupported(format!(
                "its {role} space {} starts at {start}; bco takes Discrete spaces that start at 0 \
                 (wrap the env to shift its actions)",
                describe()
            )));
        }
        return Ok(Space::Discrete { n });
    }
    if space
        .is_instance(&spaces.getattr("Box").map_err(err)?)
        .map_err(err)?
    {
        let np = py.import("numpy").map_err(err)?;
        let flat = |name: &str| -> Result<Vec<f32>, EnvError> {
            let a = space.getattr(name).map_err(err)?;
            let a = np
                .call_method1("ravel", (a,))
                .and_then(|a| a.call_method1("astype", ("float32",)))
                .and_then(|a| a.call_method0("tolist"))
                .map_err(err)?;
            a.extract::<Vec<f32>>().map_err(err)
        };
        let shape: Vec<usize> = space
            .getattr("shape")
            .and_then(|s| s.extract())
            .map_err(err)?;
        return Ok(Space::Box {
            low: flat("low")?,
            high: flat("high")?,
            shape,
        });
    }
    Err(unsupported(format!(
        "its {role} space is {}; bco takes Box and Discrete spaces (flatten others with \
         gymnasium.wrappers.FlattenObservation, or wrap the env)",
        describe()
    )))
}
