//! Which Burn backend runs the model: `flex` (pure-Rust CPU, default), `ndarray` (deprecated
//! CPU backend) or `wgpu` (GPU through Vulkan/Metal/DX12, or Mesa's software Vulkan). A wgpu
//! device that cannot start is an error that says why, never a silent fallback to the CPU.

use std::fmt;
use std::str::FromStr;
use std::sync::{Arc, Mutex};

use burn::tensor::{Device, DeviceKind, Tensor, TensorData};

use crate::error::{Error, OptionField, Result};
use crate::message;

/// A backend choice, by the name it parses from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Backend {
    /// Burn's flex CPU backend.
    #[default]
    Flex,
    /// Burn's ndarray CPU backend (deprecated upstream, kept for comparison).
    Ndarray,
    /// Burn's wgpu backend.
    Wgpu,
}

impl Backend {
    /// Its name (what [`str::parse`] takes).
    pub fn name(self) -> &'static str {
        match self {
            Backend::Flex => "flex",
            Backend::Ndarray => "ndarray",
            Backend::Wgpu => "wgpu",
        }
    }
}

impl fmt::Display for Backend {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Backend {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "flex" => Ok(Backend::Flex),
            "ndarray" => Ok(Backend::Ndarray),
            "wgpu" => Ok(Backend::Wgpu),
            other => Err(format!("unknown backend `{other}`; use flex, ndarray or wgpu")),
        }
    }
}

/// Parses a wgpu device name: `N` or `discrete:N` (the N-th discrete GPU), `integrated:N`,
/// `virtual:N`, `cpu` (a software adapter such as Mesa's lavapipe) or `default`.
pub fn parse_device_kind(s: &str) -> Result<DeviceKind> {
    let bad = || {
        Error::InvalidOption(message![
            OptionField::Device,
            format!(
                " {s:?} is not a device; use N (the N-th discrete GPU), discrete:N, integrated:N, virtual:N, cpu \
                 or default"
            ),
        ])
    };
    let s = s.trim().to_ascii_lowercase();
    let (kind, index) = match s.split_once(':') {
        Some((k, i)) => (k.to_string(), Some(i.parse::<usize>().map_err(|_| bad())?)),
        None => match s.parse::<usize>() {
            Ok(i) => ("discrete".to_string(), Some(i)),
            Err(_) => (s.clone(), None),
        },
    };
    Ok(match (kind.as_str(), index) {
        ("default", None) => DeviceKind::DefaultDevice,
        ("cpu", None) => DeviceKind::Cpu,
        ("discrete", Some(i)) => DeviceKind::DiscreteGpu(i),
        ("integrated", Some(i)) => DeviceKind::IntegratedGpu(i),
        ("virtual", Some(i)) => DeviceKind::VirtualGpu(i),
        _ => return Err(bad()),
    })
}

/// The device for `backend` (and the named `device`, for wgpu), checked by running a small tensor
/// through it and reading it back.
pub fn device(backend: Backend, device: Option<&str>) -> Result<Device> {
    let dev = match backend {
        Backend::Flex | Backend::Ndarray => {
            if let Some(d) = device
                && !matches!(d.trim(), "0" | "cpu" | "default")
            {
                return Err(Error::InvalidOption(message![
                    OptionField::Device,
                    format!(" {d}: the {backend} backend runs on the CPU and has no device to choose; "),
                    OptionField::Device,
                    " is for ",
                    OptionField::Backend,
                    " wgpu",
                ]));
            }
            if backend == Backend::Flex {
                Device::flex()
            } else {
                #[allow(deprecated)]
                Device::ndarray()
            }
        }
        Backend::Wgpu => {
            let kind = match device {
                Some(d) => parse_device_kind(d)?,
                None => DeviceKind::DefaultDevice,
            };
            return probe_wgpu(kind);
        }
    };
    Ok(dev)
}

fn probe_wgpu(kind: DeviceKind) -> Result<Device> {
    // The backend panics when no adapter matches; catch it and keep its message, without the
    // default hook printing a backtrace hint to stderr.
    let messages: Arc<Mutex<Vec<String>>> = Arc::new(Mutex::new(Vec::new()));
    let sink = messages.clone();
    let previous = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let text = if let Some(s) = info.payload().downcast_ref::<&str>() {
            s.to_string()
        } else if let Some(s) = info.payload().downcast_ref::<String>() {
            s.clone()
        } else {
            "unknown panic".to_string()
        };
        // The first panic is the cause (often on the backend's own thread); later ones are
        // its consequences, such as a closed channel.
        sink.lock().unwrap().push(text);
    }));
    let kind_for_probe = kind.clone();
    let outcome = std::panic::catch_unwind(move || {
        let device = Device::wgpu(kind_for_probe);
        let t: Tensor<1> = Tensor::from_data(TensorData::new(vec![1.0f32, 2.0, 3.0], [3]), &device);
        let back = (t * 2.0).try_into_vec_as::<f32>();
        (device, back)
    });
    std::panic::set_hook(previous);
    let why = match outcome {
        Ok((device, Ok(values))) if values == [2.0, 4.0, 6.0] => return Ok(device),
        Ok((_, Ok(values))) => format!("a test computation returned {values:?} instead of [2, 4, 6]"),
        Ok((_, Err(e))) => format!("reading a test tensor back failed: {e:?}"),
        Err(_) => messages.lock().unwrap().first().cloned().unwrap_or_else(|| "the backend panicked".to_string()),
    };
    let why = why.lines().next().unwrap_or("").trim().to_string();
    Err(Error::Backend(message![
        format!(
            "the wgpu backend cannot start on device {kind:?}: {why}. Install a GPU driver with Vulkan support, or \
             Mesa's software Vulkan (apt install mesa-vulkan-drivers libvulkan1), or use "
        ),
        OptionField::Backend,
        " flex",
    ]))
}
