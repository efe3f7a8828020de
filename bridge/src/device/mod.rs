//! Haptic devices behind one small trait: [`HapticDevice`] reads the stylus (position, velocity,
//! buttons) and commands a force, once per servo frame; errors carry a [`ErrorKind`] (fatal: zero force
//! and stop; non-fatal: note it and carry on) that the runner acts on without knowing the device. Two
//! implementations: [`sim::SimDevice`] (a stylus point mass held by the simulated patient's hand) and
//! [`openhaptics`] (a Geomagic Touch through OpenHaptics' libHD, loaded at run time).

pub mod openhaptics;
pub mod sim;

use iart_core::curves::Curve;
use iart_core::V3;

/// One reading of the device, in the device frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeviceSample {
    /// Stylus position (mm).
    pub pos: V3,
    /// Stylus velocity (mm/s).
    pub vel: V3,
    /// Button bit mask (bit 0 = button 1, ...).
    pub buttons: u8,
}

/// What generic code does about a device error.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ErrorKind {
    /// The device cannot be trusted any more: command zero force and stop the servo.
    Fatal,
    /// A transient problem (e.g. a force error such as warm motors): note it and keep going.
    NonFatal,
}

/// A device failure.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DeviceError {
    /// An error reported by the HD library (`hdGetError`).
    #[error("{op}: {name} (0x{code:04x}, internal {internal})")]
    Hd {
        /// The HD call or phase during which it was reported.
        op: &'static str,
        /// `HDErrorInfo::errorCode`.
        code: u32,
        /// `HDErrorInfo::internalErrorCode`.
        internal: i32,
        /// The symbolic name of `code` (`HD_COMM_ERROR`, ...).
        name: &'static str,
    },
    /// The HD library could not be loaded.
    #[error("cannot load the OpenHaptics HD library: tried {tried}; last error: {last_error}")]
    LibraryNotFound {
        /// Every path or name tried, comma-separated.
        tried: String,
        /// The loader's message for the last one.
        last_error: String,
    },
    /// The library lacks a function the bridge needs.
    #[error("{library} has no symbol {symbol}: {message}")]
    MissingSymbol {
        library: String,
        symbol: &'static str,
        message: String,
    },
    /// The device produced a non-finite reading.
    #[error("device reading is not finite: {0}")]
    BadReading(&'static str),
    /// Anything else, with context.
    #[error("{0}")]
    Other(String),
}

impl DeviceError {
    /// Fatal or not. HD force errors (0x02xx: HD_WARM_MOTORS, HD_EXCEEDED_MAX_FORCE, ...) are non-fatal;
    /// every other HD error (function, device, communication, timer, frame, scheduler, licence) and every
    /// loading error is fatal. A non-finite reading is non-fatal (the servo outputs no force for it).
    pub fn kind(&self) -> ErrorKind {
        match self {
            DeviceError::Hd { code, .. } if (0x0200..0x0300).contains(code) => ErrorKind::NonFatal,
            DeviceError::BadReading(_) => ErrorKind::NonFatal,
            _ => ErrorKind::Fatal,
        }
    }
}

/// What the servo loop does next (after a frame, or after a device error).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flow {
    /// Keep running.
    Continue,
    /// Output zero force and stop (for OpenHaptics: the callback returns `HD_CALLBACK_DONE`).
    Stop,
}

/// Static facts about a device.
#[derive(Debug, Clone, PartialEq)]
pub struct DeviceInfo {
    /// Name sent in BRIDGE_WELCOME (`sim`, `openhaptics:<model>`).
    pub name: String,
    /// The device's hard force limit (N); the servo clamps to min(configured, this).
    pub peak_force_n: f64,
    /// The device's continuous force rating (N).
    pub continuous_force_n: f64,
}

/// A haptic device, driven one servo frame at a time: [`HapticDevice::read`] then
/// [`HapticDevice::command`]. Implementations must not allocate or block in either.
pub trait HapticDevice {
    /// Name and limits.
    fn info(&self) -> DeviceInfo;

    /// The stylus state for this frame.
    fn read(&mut self) -> Result<DeviceSample, DeviceError>;

    /// The force (N) to output for this frame.
    fn command(&mut self, force: V3) -> Result<(), DeviceError>;

    /// Command zero force.
    fn zero_force(&mut self) -> Result<(), DeviceError> {
        self.command(V3::zeros())
    }

    /// The reference curve changed (a new TRAJECTORY). Real devices ignore it; the simulated patient
    /// starts tracking the new curve. Rare, so it may allocate.
    fn reference_changed(&mut self, _curve: &Curve) {}
}

impl<T: HapticDevice + ?Sized> HapticDevice for &mut T {
    fn info(&self) -> DeviceInfo {
        (**self).info()
    }
    fn read(&mut self) -> Result<DeviceSample, DeviceError> {
        (**self).read()
    }
    fn command(&mut self, force: V3) -> Result<(), DeviceError> {
        (**self).command(force)
    }
    fn zero_force(&mut self) -> Result<(), DeviceError> {
        (**self).zero_force()
    }
    fn reference_changed(&mut self, curve: &Curve) {
        (**self).reference_changed(curve)
    }
}

impl<T: HapticDevice + ?Sized> HapticDevice for Box<T> {
    fn info(&self) -> DeviceInfo {
        (**self).info()
    }
    fn read(&mut self) -> Result<DeviceSample, DeviceError> {
        (**self).read()
    }
    fn command(&mut self, force: V3) -> Result<(), DeviceError> {
        (**self).command(force)
    }
    fn zero_force(&mut self) -> Result<(), DeviceError> {
        (**self).zero_force()
    }
    fn reference_changed(&mut self, curve: &Curve) {
        (**self).reference_changed(curve)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frames(mut dev: impl HapticDevice, n: usize) -> DeviceSample {
        for _ in 0..n {
            dev.command(V3::new(0.0, 0.0, 0.3)).unwrap();
        }
        dev.read().unwrap()
    }

    #[test]
    fn borrowed_and_boxed_devices_are_devices() {
        let cfg = sim::SimConfig::preset(1, "line", 2).unwrap();
        let mut owned = sim::SimDevice::new(cfg.clone());
        let a = frames(&mut owned, 100);
        assert_eq!(
            owned.read().unwrap(),
            a,
            "the borrow drove the owned device"
        );
        let boxed: Box<dyn HapticDevice> = Box::new(sim::SimDevice::new(cfg));
        let b = frames(boxed, 100);
        assert_eq!(a, b, "same seed, same forces, same result");
        assert!(
            a.pos[2]
                > sim::SimDevice::new(sim::SimConfig::preset(1, "line", 2).unwrap())
                    .read()
                    .unwrap()
                    .pos[2]
        );
    }

    #[test]
    fn hd_force_errors_are_non_fatal_and_the_rest_fatal() {
        let e = |code| DeviceError::Hd {
            op: "t",
            code,
            internal: 0,
            name: "x",
        };
        for code in [0x0200, 0x0201, 0x0202, 0x0203, 0x0204] {
            assert_eq!(e(code).kind(), ErrorKind::NonFatal, "{code:#x}");
        }
        for code in [
            0x0100, 0x0104, 0x0300, 0x0302, 0x0304, 0x0400, 0x0501, 0x0600,
        ] {
            assert_eq!(e(code).kind(), ErrorKind::Fatal, "{code:#x}");
        }
        assert_eq!(
            DeviceError::LibraryNotFound {
                tried: "a".into(),
                last_error: "b".into()
            }
            .kind(),
            ErrorKind::Fatal
        );
    }
}
