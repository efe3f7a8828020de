//! The Geomagic Touch through OpenHaptics' HD API, loaded at run time with `libloading` (no link-time
//! dependency, so the bridge builds and runs without the SDK). [`OpenHaptics::open`] loads libHD
//! (`IART_LIBHD`, else the usual names), calls `hdInitDevice` (a named configuration or
//! `HD_DEFAULT_DEVICE`) and `hdEnable(HD_FORCE_OUTPUT)`; [`OpenHaptics::start`] schedules one asynchronous
//! callback at `HD_MAX_SCHEDULER_PRIORITY` and starts the scheduler. Each callback is one servo frame:
//! `hdBeginFrame(hdGetCurrentDevice())`, the [`FrameHandler`] reads `HD_CURRENT_POSITION`,
//! `HD_CURRENT_VELOCITY`, `HD_CURRENT_BUTTONS` and sets `HD_CURRENT_FORCE` through an [`HdFrame`], then
//! `hdEndFrame`, and the error stack is drained: force errors (0x02xx) are reported and the loop goes on;
//! any other error stops it after a zero-force frame and `hdDisable(HD_FORCE_OUTPUT)`.
//!
//! Constants and signatures are those of OpenHaptics 3.x `hdDefines.h`, `hdDevice.h`, `hdScheduler.h`
//! (`HDAPIENTRY`/`HDCALLBACK` are `__stdcall` on 32-bit Windows, the C convention elsewhere, hence
//! `extern "system"`).

use std::ffi::{c_char, c_int, c_ushort, c_void, CStr, CString, OsStr, OsString};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use iart_core::V3;
use libloading::Library;

use super::{DeviceError, DeviceInfo, DeviceSample, Flow, HapticDevice};
use crate::control::{TOUCH_CONTINUOUS_FORCE_N, TOUCH_PEAK_FORCE_N};

/// Types and values of OpenHaptics' `hdDefines.h` / `hdScheduler.h` that the bridge uses.
pub mod hd {
    use std::ffi::{c_int, c_uint, c_ulong, c_ushort, c_void};

    pub type HHD = c_uint;
    pub type HDenum = c_uint;
    pub type HDerror = c_uint;
    pub type HDCallbackCode = c_uint;
    pub type HDSchedulerHandle = c_ulong;
    /// `HDCallbackCode (HDCALLBACK *)(void *pUserData)`.
    pub type HDSchedulerCallback =
        unsafe extern "system" fn(user_data: *mut c_void) -> HDCallbackCode;

    /// `HDErrorInfo`.
    #[repr(C)]
    #[derive(Debug, Clone, Copy)]
    pub struct HDErrorInfo {
        pub error_code: HDerror,
        pub internal_error_code: c_int,
        pub h_hd: HHD,
    }

    pub const HD_SUCCESS: HDerror = 0x0000;
    // Function errors.
    pub const HD_INVALID_ENUM: HDerror = 0x0100;
    pub const HD_INVALID_VALUE: HDerror = 0x0101;
    pub const HD_INVALID_OPERATION: HDerror = 0x0102;
    pub const HD_INVALID_INPUT_TYPE: HDerror = 0x0103;
    pub const HD_BAD_HANDLE: HDerror = 0x0104;
    // Force errors (non-fatal for the bridge).
    pub const HD_WARM_MOTORS: HDerror = 0x0200;
    pub const HD_EXCEEDED_MAX_FORCE: HDerror = 0x0201;
    pub const HD_EXCEEDED_MAX_FORCE_IMPULSE: HDerror = 0x0202;
    pub const HD_EXCEEDED_MAX_VELOCITY: HDerror = 0x0203;
    pub const HD_FORCE_ERROR: HDerror = 0x0204;
    // Device errors.
    pub const HD_DEVICE_FAULT: HDerror = 0x0300;
    pub const HD_DEVICE_ALREADY_INITIATED: HDerror = 0x0301;
    pub const HD_COMM_ERROR: HDerror = 0x0302;
    pub const HD_COMM_CONFIG_ERROR: HDerror = 0x0303;
    pub const HD_TIMER_ERROR: HDerror = 0x0304;
    // Haptic rendering context.
    pub const HD_ILLEGAL_BEGIN: HDerror = 0x0400;
    pub const HD_ILLEGAL_END: HDerror = 0x0401;
    pub const HD_FRAME_ERROR: HDerror = 0x0402;
    // Scheduler and licensing.
    pub const HD_INVALID_PRIORITY: HDerror = 0x0500;
    pub const HD_SCHEDULER_FULL: HDerror = 0x0501;
    pub const HD_INVALID_LICENSE: HDerror = 0x0600;

    pub const HD_CURRENT_BUTTONS: HDenum = 0x2000;
    pub const HD_CURRENT_POSITION: HDenum = 0x2050;
    pub const HD_CURRENT_VELOCITY: HDenum = 0x2051;
    pub const HD_DEVICE_MODEL_TYPE: HDenum = 0x2501;
    pub const HD_NOMINAL_MAX_FORCE: HDenum = 0x2603;
    pub const HD_NOMINAL_MAX_CONTINUOUS_FORCE: HDenum = 0x2604;
    pub const HD_CURRENT_FORCE: HDenum = 0x2700;
    pub const HD_FORCE_OUTPUT: HDenum = 0x4000;

    /// `USHRT_MAX`.
    pub const HD_MAX_SCHEDULER_PRIORITY: c_ushort = c_ushort::MAX;
    pub const HD_CALLBACK_DONE: HDCallbackCode = 0;
    pub const HD_CALLBACK_CONTINUE: HDCallbackCode = 1;
    pub const HD_INVALID_HANDLE: HHD = 0xFFFF_FFFF;

    /// The symbolic name of an HD error code.
    pub fn error_name(code: HDerror) -> &'static str {
        match code {
            HD_SUCCESS => "HD_SUCCESS",
            HD_INVALID_ENUM => "HD_INVALID_ENUM",
            HD_INVALID_VALUE => "HD_INVALID_VALUE",
            HD_INVALID_OPERATION => "HD_INVALID_OPERATION",
            HD_INVALID_INPUT_TYPE => "HD_INVALID_INPUT_TYPE",
            HD_BAD_HANDLE => "HD_BAD_HANDLE",
            HD_WARM_MOTORS => "HD_WARM_MOTORS",
            HD_EXCEEDED_MAX_FORCE => "HD_EXCEEDED_MAX_FORCE",
            HD_EXCEEDED_MAX_FORCE_IMPULSE => "HD_EXCEEDED_MAX_FORCE_IMPULSE",
            HD_EXCEEDED_MAX_VELOCITY => "HD_EXCEEDED_MAX_VELOCITY",
            HD_FORCE_ERROR => "HD_FORCE_ERROR",
            HD_DEVICE_FAULT => "HD_DEVICE_FAULT",
            HD_DEVICE_ALREADY_INITIATED => "HD_DEVICE_ALREADY_INITIATED",
            HD_COMM_ERROR => "HD_COMM_ERROR",
            HD_COMM_CONFIG_ERROR => "HD_COMM_CONFIG_ERROR",
            HD_TIMER_ERROR => "HD_TIMER_ERROR",
            HD_ILLEGAL_BEGIN => "HD_ILLEGAL_BEGIN",
            HD_ILLEGAL_END => "HD_ILLEGAL_END",
            HD_FRAME_ERROR => "HD_FRAME_ERROR",
            HD_INVALID_PRIORITY => "HD_INVALID_PRIORITY",
            HD_SCHEDULER_FULL => "HD_SCHEDULER_FULL",
            HD_INVALID_LICENSE => "HD_INVALID_LICENSE",
            _ => "unknown HD error",
        }
    }
}

use hd::*;

/// Environment variable naming the libHD to load (a path or a name for the dynamic loader).
pub const ENV_LIBHD: &str = "IART_LIBHD";

/// Names tried, in order, when `IART_LIBHD` is not set.
#[cfg(not(windows))]
pub const DEFAULT_LIBRARY_NAMES: &[&str] = &[
    "libHD.so",
    "libHD.so.3.4",
    "libHD.so.3.4.0",
    "libHD.so.3",
    "/usr/lib/libHD.so",
    "/usr/lib64/libHD.so",
    "/usr/local/lib/libHD.so",
];
/// Names tried, in order, when `IART_LIBHD` is not set.
#[cfg(windows)]
pub const DEFAULT_LIBRARY_NAMES: &[&str] = &["hd.dll", "HD.dll"];

/// Where to look for libHD.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LibrarySearch {
    /// Paths or loader names, tried in order.
    candidates: Vec<OsString>,
    /// Where the list came from, for error messages.
    origin: &'static str,
}

impl LibrarySearch {
    /// `IART_LIBHD` if set (only that), else [`DEFAULT_LIBRARY_NAMES`].
    pub fn from_env() -> LibrarySearch {
        LibrarySearch::from_env_value(std::env::var_os(ENV_LIBHD))
    }

    /// As [`LibrarySearch::from_env`], given the variable's value (pure, for tests).
    pub fn from_env_value(value: Option<OsString>) -> LibrarySearch {
        match value {
            Some(v) if !v.is_empty() => LibrarySearch {
                candidates: vec![v],
                origin: "from IART_LIBHD",
            },
            _ => LibrarySearch::defaults(),
        }
    }

    /// The default names.
    pub fn defaults() -> LibrarySearch {
        LibrarySearch {
            candidates: DEFAULT_LIBRARY_NAMES.iter().map(OsString::from).collect(),
            origin: "default names; set IART_LIBHD to the library's path",
        }
    }

    /// Exactly these candidates.
    pub fn paths<I: IntoIterator<Item = P>, P: AsRef<OsStr>>(paths: I) -> LibrarySearch {
        LibrarySearch {
            candidates: paths.into_iter().map(|p| p.as_ref().to_owned()).collect(),
            origin: "given paths",
        }
    }

    /// The candidates, in order.
    pub fn candidates(&self) -> &[OsString] {
        &self.candidates
    }
}

type FnInitDevice = unsafe extern "system" fn(*const c_char) -> HHD;
type FnHandle = unsafe extern "system" fn(HHD);
type FnGetHandle = unsafe extern "system" fn() -> HHD;
type FnGetError = unsafe extern "system" fn() -> HDErrorInfo;
type FnEnum = unsafe extern "system" fn(HDenum);
type FnGetDoublev = unsafe extern "system" fn(HDenum, *mut f64);
type FnGetIntegerv = unsafe extern "system" fn(HDenum, *mut c_int);
type FnSetDoublev = unsafe extern "system" fn(HDenum, *const f64);
type FnGetString = unsafe extern "system" fn(HDenum) -> *const c_char;
type FnVoid = unsafe extern "system" fn();
type FnScheduleAsync =
    unsafe extern "system" fn(HDSchedulerCallback, *mut c_void, c_ushort) -> HDSchedulerHandle;
type FnUnschedule = unsafe extern "system" fn(HDSchedulerHandle);

/// The HD entry points, resolved once. Function pointers stay valid while `_lib` is loaded, and `_lib`
/// is the last field, so it is dropped last.
struct HdApi {
    init_device: FnInitDevice,
    disable_device: FnHandle,
    get_current_device: FnGetHandle,
    begin_frame: FnHandle,
    end_frame: FnHandle,
    get_error: FnGetError,
    enable: FnEnum,
    disable: FnEnum,
    get_doublev: FnGetDoublev,
    get_integerv: FnGetIntegerv,
    set_doublev: FnSetDoublev,
    get_string: FnGetString,
    start_scheduler: FnVoid,
    stop_scheduler: FnVoid,
    schedule_asynchronous: FnScheduleAsync,
    unschedule: FnUnschedule,
    /// Which candidate loaded.
    loaded_from: String,
    /// The library exports the fake's test hooks (`fakehd_inject_error`): not a real device.
    is_fake: bool,
    _lib: Library,
}

impl std::fmt::Debug for HdApi {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HdApi")
            .field("loaded_from", &self.loaded_from)
            .field("is_fake", &self.is_fake)
            .finish_non_exhaustive()
    }
}

/// Resolve `name` in `lib` as a `T` (a function pointer type).
///
/// # Safety
/// `T` must be the symbol's true type.
unsafe fn symbol<T: Copy>(lib: &Library, from: &str, name: &'static str) -> Result<T, DeviceError> {
    lib.get::<T>(name.as_bytes())
        .map(|s| *s)
        .map_err(|e| DeviceError::MissingSymbol {
            library: from.to_string(),
            symbol: name,
            message: e.to_string(),
        })
}

impl HdApi {
    fn load(search: &LibrarySearch) -> Result<HdApi, DeviceError> {
        let mut last_error = String::from("no candidates");
        for cand in &search.candidates {
            // SAFETY: loading libHD runs its initialisers; that is what using the SDK means.
            match unsafe { Library::new(cand) } {
                Ok(lib) => return HdApi::resolve(lib, cand.to_string_lossy().into_owned()),
                Err(e) => last_error = e.to_string(),
            }
        }
        let names: Vec<String> = search
            .candidates
            .iter()
            .map(|c| c.to_string_lossy().into_owned())
            .collect();
        Err(DeviceError::LibraryNotFound {
            tried: format!("{} ({})", names.join(", "), search.origin),
            last_error,
        })
    }

    fn resolve(lib: Library, from: String) -> Result<HdApi, DeviceError> {
        // SAFETY: each type below is the prototype declared in hdDevice.h / hdScheduler.h.
        unsafe {
            let is_fake = lib.get::<FnVoid>(b"fakehd_inject_error").is_ok();
            Ok(HdApi {
                init_device: symbol(&lib, &from, "hdInitDevice")?,
                disable_device: symbol(&lib, &from, "hdDisableDevice")?,
                get_current_device: symbol(&lib, &from, "hdGetCurrentDevice")?,
                begin_frame: symbol(&lib, &from, "hdBeginFrame")?,
                end_frame: symbol(&lib, &from, "hdEndFrame")?,
                get_error: symbol(&lib, &from, "hdGetError")?,
                enable: symbol(&lib, &from, "hdEnable")?,
                disable: symbol(&lib, &from, "hdDisable")?,
                get_doublev: symbol(&lib, &from, "hdGetDoublev")?,
                get_integerv: symbol(&lib, &from, "hdGetIntegerv")?,
                set_doublev: symbol(&lib, &from, "hdSetDoublev")?,
                get_string: symbol(&lib, &from, "hdGetString")?,
                start_scheduler: symbol(&lib, &from, "hdStartScheduler")?,
                stop_scheduler: symbol(&lib, &from, "hdStopScheduler")?,
                schedule_asynchronous: symbol(&lib, &from, "hdScheduleAsynchronous")?,
                unschedule: symbol(&lib, &from, "hdUnschedule")?,
                loaded_from: from,
                is_fake,
                _lib: lib,
            })
        }
    }

    /// Pop one error off the HD error stack (`None` when it is empty).
    fn pop_error(&self, op: &'static str) -> Option<DeviceError> {
        // SAFETY: hdGetError takes no arguments and returns the struct by value.
        let info = unsafe { (self.get_error)() };
        (info.error_code != HD_SUCCESS).then_some(DeviceError::Hd {
            op,
            code: info.error_code,
            internal: info.internal_error_code,
            name: error_name(info.error_code),
        })
    }

    /// Drain the error stack (bounded), returning the first fatal error, else the first one.
    fn first_error(&self, op: &'static str) -> Option<DeviceError> {
        let mut found: Option<DeviceError> = None;
        for _ in 0..32 {
            let Some(e) = self.pop_error(op) else { break };
            let fatal = e.kind() == super::ErrorKind::Fatal;
            match &found {
                Some(f) if f.kind() == super::ErrorKind::Fatal => {}
                Some(_) if !fatal => {}
                _ => found = Some(e),
            }
        }
        found
    }

    fn get3(&self, pname: HDenum) -> V3 {
        let mut v = [f64::NAN; 3];
        // SAFETY: the parameters read here are 3 doubles; `v` has room for them.
        unsafe { (self.get_doublev)(pname, v.as_mut_ptr()) };
        V3::from(v)
    }

    fn get1(&self, pname: HDenum) -> f64 {
        // Some parameters are arrays on some devices: leave room.
        let mut v = [f64::NAN; 16];
        // SAFETY: as in get3, with room to spare.
        unsafe { (self.get_doublev)(pname, v.as_mut_ptr()) };
        v[0]
    }

    /// One frame that outputs zero force, then force output off. Errors are left on the stack.
    fn zero_frame(&self) {
        // SAFETY: plain HD calls with valid arguments.
        unsafe {
            let h = (self.get_current_device)();
            (self.begin_frame)(h);
            (self.set_doublev)(HD_CURRENT_FORCE, [0.0f64; 3].as_ptr());
            (self.end_frame)(h);
            (self.disable)(HD_FORCE_OUTPUT);
        }
    }
}

/// The code run inside the HD scheduler's callback, once per servo frame.
pub trait FrameHandler: Send + 'static {
    /// One frame: read the device, command a force. Must not allocate or block.
    fn frame(&mut self, dev: &mut HdFrame<'_>) -> Flow;
    /// An error popped off the HD error stack during this frame.
    fn error(&mut self, err: DeviceError) -> Flow;
}

/// The device inside one `hdBeginFrame` / `hdEndFrame`: the [`HapticDevice`] a [`FrameHandler`] sees.
pub struct HdFrame<'a> {
    api: &'a HdApi,
    info: &'a DeviceInfo,
}

impl HapticDevice for HdFrame<'_> {
    fn info(&self) -> DeviceInfo {
        self.info.clone()
    }

    fn read(&mut self) -> Result<DeviceSample, DeviceError> {
        let pos = self.api.get3(HD_CURRENT_POSITION);
        let vel = self.api.get3(HD_CURRENT_VELOCITY);
        let mut buttons: c_int = 0;
        // SAFETY: HD_CURRENT_BUTTONS is one HDint.
        unsafe { (self.api.get_integerv)(HD_CURRENT_BUTTONS, &mut buttons) };
        if !pos.iter().chain(vel.iter()).all(|x| x.is_finite()) {
            return Err(DeviceError::BadReading(
                "HD_CURRENT_POSITION / HD_CURRENT_VELOCITY",
            ));
        }
        Ok(DeviceSample {
            pos,
            vel,
            buttons: (buttons & 0xff) as u8,
        })
    }

    fn command(&mut self, force: V3) -> Result<(), DeviceError> {
        // The C API takes a plain array of 3 doubles.
        let f: [f64; 3] = if force.iter().all(|x| x.is_finite()) {
            force.into()
        } else {
            [0.0; 3]
        };
        // SAFETY: HD_CURRENT_FORCE takes 3 doubles.
        unsafe { (self.api.set_doublev)(HD_CURRENT_FORCE, f.as_ptr()) };
        Ok(())
    }
}

/// An initialised Touch with force output enabled, not yet running.
#[derive(Debug)]
pub struct OpenHaptics {
    api: Arc<HdApi>,
    hhd: HHD,
    info: DeviceInfo,
}

impl OpenHaptics {
    /// Load libHD from `search`, initialise the device `name` (`None`: `HD_DEFAULT_DEVICE`) and enable
    /// force output.
    pub fn open(name: Option<&str>, search: &LibrarySearch) -> Result<OpenHaptics, DeviceError> {
        let api = Arc::new(HdApi::load(search)?);
        if api.is_fake {
            tracing::warn!(library = %api.loaded_from, "loaded the FAKE libHD (fakehd): no real device");
        }
        // Clear anything left on the stack by an earlier user in this process.
        while api.pop_error("stale").is_some() {}
        let cname = name
            .map(|n| {
                CString::new(n).map_err(|_| {
                    DeviceError::Other(format!("device name {n:?} contains a NUL byte"))
                })
            })
            .transpose()?;
        // SAFETY: a NUL-terminated name or NULL (HD_DEFAULT_DEVICE).
        let hhd =
            unsafe { (api.init_device)(cname.as_ref().map_or(std::ptr::null(), |c| c.as_ptr())) };
        let shown = name.unwrap_or("HD_DEFAULT_DEVICE");
        if let Some(e) = api.first_error("hdInitDevice") {
            if e.kind() == super::ErrorKind::Fatal || hhd == HD_INVALID_HANDLE {
                return Err(DeviceError::Other(format!(
                    "hdInitDevice({shown}) in {}: {e}",
                    api.loaded_from
                )));
            }
        }
        if hhd == HD_INVALID_HANDLE {
            return Err(DeviceError::Other(format!(
                "hdInitDevice({shown}) in {} returned HD_INVALID_HANDLE",
                api.loaded_from
            )));
        }
        // SAFETY: a valid enum; the returned string is static in the library (or NULL).
        let model = unsafe {
            let p = (api.get_string)(HD_DEVICE_MODEL_TYPE);
            if p.is_null() {
                "unknown".to_string()
            } else {
                CStr::from_ptr(p).to_string_lossy().into_owned()
            }
        };
        let positive = |x: f64, default: f64| if x.is_finite() && x > 0.0 { x } else { default };
        let peak = positive(api.get1(HD_NOMINAL_MAX_FORCE), TOUCH_PEAK_FORCE_N);
        let continuous = positive(
            api.get1(HD_NOMINAL_MAX_CONTINUOUS_FORCE),
            TOUCH_CONTINUOUS_FORCE_N,
        );
        // Property queries a device does not support only raise function errors: not a reason to stop.
        while api.pop_error("device properties").is_some() {}
        let dev = OpenHaptics {
            info: DeviceInfo {
                name: format!("openhaptics:{model}"),
                peak_force_n: peak,
                continuous_force_n: continuous,
            },
            api,
            hhd,
        };
        // SAFETY: a valid capability.
        unsafe { (dev.api.enable)(HD_FORCE_OUTPUT) };
        if let Some(e) = dev.api.first_error("hdEnable(HD_FORCE_OUTPUT)") {
            if e.kind() == super::ErrorKind::Fatal {
                return Err(e);
            }
        }
        Ok(dev)
    }

    /// Name and limits (from `HD_DEVICE_MODEL_TYPE`, `HD_NOMINAL_MAX_FORCE`,
    /// `HD_NOMINAL_MAX_CONTINUOUS_FORCE`).
    pub fn info(&self) -> &DeviceInfo {
        &self.info
    }

    /// Which library was loaded.
    pub fn library(&self) -> &str {
        &self.api.loaded_from
    }

    /// Whether the library is the fake (`fakehd`).
    pub fn is_fake(&self) -> bool {
        self.api.is_fake
    }

    /// Schedule `handler` as an asynchronous callback at `HD_MAX_SCHEDULER_PRIORITY` and start the
    /// scheduler. On error the handler is dropped and the device disabled.
    pub fn start<H: FrameHandler>(self, handler: H) -> Result<RunningHd<H>, DeviceError> {
        let done = Arc::new(AtomicBool::new(false));
        let state = Box::into_raw(Box::new(CallbackState {
            api: Arc::clone(&self.api),
            info: self.info.clone(),
            handler,
            done: Arc::clone(&done),
        }));
        // SAFETY: `state` stays valid until `RunningHd` reclaims it after hdStopScheduler.
        let handle = unsafe {
            (self.api.schedule_asynchronous)(
                trampoline::<H>,
                state as *mut c_void,
                HD_MAX_SCHEDULER_PRIORITY,
            )
        };
        let mut running = RunningHd {
            device: self,
            handle,
            state,
            done,
            stopped: false,
        };
        if let Some(e) = running.device.api.first_error("hdScheduleAsynchronous") {
            if e.kind() == super::ErrorKind::Fatal {
                running.shutdown();
                return Err(e);
            }
        }
        // SAFETY: no arguments.
        unsafe { (running.device.api.start_scheduler)() };
        if let Some(e) = running.device.api.first_error("hdStartScheduler") {
            if e.kind() == super::ErrorKind::Fatal {
                running.shutdown();
                return Err(e);
            }
        }
        Ok(running)
    }
}

impl Drop for OpenHaptics {
    fn drop(&mut self) {
        // SAFETY: the handle came from hdInitDevice; the scheduler is stopped (RunningHd drops first).
        unsafe {
            (self.api.disable)(HD_FORCE_OUTPUT);
            (self.api.disable_device)(self.hhd);
        }
        while self.api.pop_error("shutdown").is_some() {}
    }
}

struct CallbackState<H> {
    api: Arc<HdApi>,
    info: DeviceInfo,
    handler: H,
    /// Set when the callback returned `HD_CALLBACK_DONE`.
    done: Arc<AtomicBool>,
}

impl<H: FrameHandler> CallbackState<H> {
    /// Feed every error on the stack to the handler; `Stop` if it asked for it.
    fn drain(&mut self, op: &'static str) -> Flow {
        let mut flow = Flow::Continue;
        for _ in 0..32 {
            let Some(e) = self.api.pop_error(op) else {
                break;
            };
            if self.handler.error(e) == Flow::Stop {
                flow = Flow::Stop;
            }
        }
        flow
    }

    fn finish(&mut self) -> HDCallbackCode {
        self.api.zero_frame();
        while self.api.pop_error("zero-force frame").is_some() {}
        self.done.store(true, Ordering::Release);
        HD_CALLBACK_DONE
    }

    fn run_frame(&mut self) -> HDCallbackCode {
        let api = Arc::clone(&self.api);
        // SAFETY: plain HD calls inside the scheduler thread, as the SDK requires.
        unsafe {
            let h = (api.get_current_device)();
            (api.begin_frame)(h);
            if self.drain("hdBeginFrame") == Flow::Stop {
                (api.set_doublev)(HD_CURRENT_FORCE, [0.0f64; 3].as_ptr());
                (api.end_frame)(h);
                return self.finish();
            }
            let flow = {
                let mut frame = HdFrame {
                    api: &api,
                    info: &self.info,
                };
                self.handler.frame(&mut frame)
            };
            (api.end_frame)(h);
            let after = self.drain("hdEndFrame");
            if flow == Flow::Stop || after == Flow::Stop {
                return self.finish();
            }
        }
        HD_CALLBACK_CONTINUE
    }
}

unsafe extern "system" fn trampoline<H: FrameHandler>(user_data: *mut c_void) -> HDCallbackCode {
    // SAFETY: `user_data` is the `CallbackState<H>` leaked by `OpenHaptics::start`, used only by the
    // scheduler thread until `RunningHd` stops the scheduler and reclaims it.
    let state = unsafe { &mut *(user_data as *mut CallbackState<H>) };
    if state.done.load(Ordering::Acquire) {
        return HD_CALLBACK_DONE;
    }
    match catch_unwind(AssertUnwindSafe(|| state.run_frame())) {
        Ok(code) => code,
        Err(panic) => {
            // Never unwind into C: stop with zero force, and say why (the runner marks itself faulted).
            let msg = crate::runner::panic_message(&*panic);
            let _ = catch_unwind(AssertUnwindSafe(|| {
                state
                    .handler
                    .error(DeviceError::Other(format!("the servo panicked: {msg}")))
            }));
            let _ = catch_unwind(AssertUnwindSafe(|| state.finish()));
            state.done.store(true, Ordering::Release);
            HD_CALLBACK_DONE
        }
    }
}

/// A running OpenHaptics servo: the callback is scheduled and the scheduler runs. Dropping it (or
/// [`RunningHd::stop`]) stops the scheduler, unschedules the callback and disables the device.
pub struct RunningHd<H: FrameHandler> {
    device: OpenHaptics,
    handle: HDSchedulerHandle,
    state: *mut CallbackState<H>,
    done: Arc<AtomicBool>,
    stopped: bool,
}

// SAFETY: the raw state pointer is only dereferenced by the scheduler thread while it runs and by the
// owner after stopping it; `H: Send`.
unsafe impl<H: FrameHandler> Send for RunningHd<H> {}

impl<H: FrameHandler> RunningHd<H> {
    /// The device's name and limits.
    pub fn info(&self) -> &DeviceInfo {
        &self.device.info
    }

    /// Whether the callback has finished (a fatal error or the handler asked to stop).
    pub fn is_done(&self) -> bool {
        self.done.load(Ordering::Acquire)
    }

    fn shutdown(&mut self) -> Option<Box<CallbackState<H>>> {
        if self.stopped {
            return None;
        }
        self.stopped = true;
        // SAFETY: canonical shutdown order (hdStopScheduler, then hdUnschedule); after the scheduler
        // has stopped nobody else touches `state`.
        unsafe {
            (self.device.api.stop_scheduler)();
            (self.device.api.unschedule)(self.handle);
        }
        while self.device.api.pop_error("hdStopScheduler").is_some() {}
        // SAFETY: `state` came from Box::into_raw in `start` and is reclaimed exactly once.
        Some(unsafe { Box::from_raw(self.state) })
    }

    /// Stop the scheduler and hand the handler back (the device is disabled when `self` is dropped).
    pub fn stop(mut self) -> H {
        let state = self.shutdown().expect("stop runs once");
        state.handler
    }
}

impl<H: FrameHandler> Drop for RunningHd<H> {
    fn drop(&mut self) {
        drop(self.shutdown());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn env_value_selects_only_that_library_else_defaults() {
        let s = LibrarySearch::from_env_value(Some("/opt/x/libHD.so".into()));
        assert_eq!(s.candidates(), &[OsString::from("/opt/x/libHD.so")]);
        let s = LibrarySearch::from_env_value(Some("".into()));
        assert_eq!(s, LibrarySearch::defaults());
        assert_eq!(
            LibrarySearch::from_env_value(None).candidates()[0],
            "libHD.so"
        );
    }

    #[test]
    fn missing_library_error_names_every_candidate() {
        let s = LibrarySearch::paths(["/nonexistent/a/libHD.so", "/nonexistent/b/libHD.so.3.4"]);
        let e = OpenHaptics::open(None, &s).unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains("/nonexistent/a/libHD.so"), "{msg}");
        assert!(msg.contains("/nonexistent/b/libHD.so.3.4"), "{msg}");
        assert!(matches!(e, DeviceError::LibraryNotFound { .. }));
        assert_eq!(e.kind(), super::super::ErrorKind::Fatal);
    }

    #[test]
    fn error_names_match_hd_defines() {
        assert_eq!(error_name(0x0200), "HD_WARM_MOTORS");
        assert_eq!(error_name(0x0302), "HD_COMM_ERROR");
        assert_eq!(error_name(0x0304), "HD_TIMER_ERROR");
        assert_eq!(HD_CURRENT_POSITION, 0x2050);
        assert_eq!(HD_MAX_SCHEDULER_PRIORITY, 0xffff);
    }
}
