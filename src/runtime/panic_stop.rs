//! Stops a panicking driver's motors before the process's panic hook reports the panic.
//!
//! A panic in a handler is caught (see `host`) and the controller then stops the crashed
//! driver's motors, but the panic hook runs first, on the panicking thread, before unwinding.
//! With `RUST_BACKTRACE` set the standard hook resolves and prints a backtrace, which takes
//! about 80 ms, while the base turns on at its last speed. The hook installed here, ahead of
//! whatever hook was there, stops the motors of the actor whose thread panics, then hands over.

use super::env::Env;
use crate::messages::events::MotorStopCause;
use std::cell::RefCell;
use std::sync::{Arc, Once};
use std::time::Duration;

/// How long the hook waits for the stop before the report goes on regardless. The stop is a
/// few bytes on the serial link; the wait only runs out when the panicking thread itself holds
/// the link (then the stop goes out as soon as unwinding lets go of it).
const STOP_WAIT: Duration = Duration::from_millis(50);

thread_local! {
    /// The actor this thread hosts, and the runtime that holds its motors.
    static HOSTED: RefCell<Option<(Arc<Env>, Arc<str>)>> = const { RefCell::new(None) };
}

/// Installs the hook, once per process.
pub(super) fn install() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        let report = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            stop_hosted_motors();
            report(info);
        }));
    });
}

/// Says that the calling thread hosts `actor` of `env` from now on.
pub(super) fn hosting(env: &Arc<Env>, actor: &Arc<str>) {
    HOSTED.with(|h| *h.borrow_mut() = Some((env.clone(), actor.clone())));
}

/// Says that the calling thread hosts `actor` of `env` until the guard is dropped, then what it
/// hosted before: the controller handles turns on simulated time on its own thread.
pub(super) fn hosting_for_now(env: &Arc<Env>, actor: &Arc<str>) -> HostingForNow {
    let before = HOSTED.with(|h| h.replace(Some((env.clone(), actor.clone()))));
    HostingForNow { before }
}

pub(super) struct HostingForNow {
    before: Option<(Arc<Env>, Arc<str>)>,
}

impl Drop for HostingForNow {
    fn drop(&mut self) {
        let before = self.before.take();
        HOSTED.with(|h| *h.borrow_mut() = before);
    }
}

fn stop_hosted_motors() {
    let Some((env, actor)) = HOSTED.with(|h| h.try_borrow().ok().and_then(|h| h.clone())) else {
        return;
    };
    // On a thread of its own, because the panicking thread may hold the serial link's lock (or
    // the registry of motors) until it unwinds. An actor without motors stops nothing.
    let (done, stopped) = crossbeam_channel::bounded(1);
    let stopper = std::thread::Builder::new()
        .name("avatar:panic-stop".into())
        .spawn(move || {
            env.stop_motors_of(&actor, MotorStopCause::DriverCrashed);
            let _ = done.send(());
        });
    if stopper.is_ok() {
        let _ = stopped.recv_timeout(STOP_WAIT);
    }
}
