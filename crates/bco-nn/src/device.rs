//! Choosing the burn device that training runs on.

use burn::tensor::Device;

use super::NnError;

/// The device names [`select_device`] accepts in this build.
pub fn available_devices() -> Vec<&'static str> {
    #[allow(unused_mut)]
    let mut names = vec!["cpu", "flex"];
    #[cfg(feature = "cuda")]
    names.extend(["cuda", "cuda:<index>"]);
    #[cfg(feature = "tch")]
    names.extend(["tch", "tch-cuda", "tch-cuda:<index>"]);
    names
}

/// The burn device called `name` (without autodiff; training adds it):
///
/// * `"cpu"` (the default) or `"flex"`: the CPU. [`Net::fit`](crate::Net::fit) trains there with
///   [`crate::cpu_fit`], on rayon's current pool ([`bco_demos::threads`]; a pool of one
///   keeps it on the calling thread; the bits do not depend on the count); inference is
///   single-threaded;
/// * `"cuda"` / `"cuda:N"`: the CUDA backend, with the `cuda` feature;
/// * `"tch"` (LibTorch on the CPU), `"tch-cuda"` / `"tch-cuda:N"`: with the `tch` feature.
///
/// Any other name, or one whose feature is off, is an [`NnError::UnknownDevice`] listing the
/// names this build accepts.
pub fn select_device(name: &str) -> Result<Device, NnError> {
    let name = name.trim();
    let unknown = || NnError::UnknownDevice {
        name: name.to_string(),
        available: available_devices().join(", "),
    };
    // `Some(index)` for "prefix" (index 0) and "prefix:N".
    #[allow(unused)]
    let indexed = |prefix: &str| -> Option<Result<usize, NnError>> {
        let rest = name.strip_prefix(prefix)?;
        if rest.is_empty() {
            return Some(Ok(0));
        }
        let index = rest.strip_prefix(':')?;
        Some(index.parse::<usize>().map_err(|_| unknown()))
    };
    match name {
        "cpu" | "flex" => return Ok(Device::flex()),
        #[cfg(feature = "tch")]
        "tch" | "libtorch" => {
            #[allow(deprecated)]
            return Ok(Device::libtorch());
        }
        _ => {}
    }
    #[cfg(feature = "tch")]
    if let Some(index) = indexed("tch-cuda") {
        #[allow(deprecated)]
        return Ok(Device::libtorch_cuda(index?));
    }
    #[cfg(feature = "cuda")]
    if let Some(index) = indexed("cuda") {
        return Ok(Device::cuda(index?));
    }
    Err(unknown())
}

/// Checks that `name` is the CPU, for `learner`, whose updates run on bco's MLP kernel on the
/// host whatever the device (so another device would be a setting that does nothing).
pub fn host_device(learner: &str, name: &str) -> Result<(), NnError> {
    if select_device(name)? == Device::flex() {
        return Ok(());
    }
    Err(NnError::BadConfig(format!(
        "{learner} trains on the CPU (bco's MLP kernel); device {name:?} serves the fits of \
         bc, bco and bco-star only: set device = \"cpu\""
    )))
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_kernel_learner_takes_the_cpu_under_either_name_and_refuses_an_unknown_device() {
        for name in ["cpu", "flex", " cpu "] {
            super::host_device("sac", name).expect("the CPU");
        }
        let msg = super::host_device("sac", "gpu0")
            .expect_err("unknown")
            .to_string();
        assert!(
            msg.contains("\"gpu0\"") && msg.contains("cpu, flex"),
            "{msg}"
        );
    }
}
