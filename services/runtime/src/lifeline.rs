//! A participant started by an orchestrator dies with it. The orchestrator names itself in
//! [`DIE_WITH`] in the participant's environment (not in a hook run between fork and exec: such
//! a hook makes every start a full fork of the orchestrator, whose address space holds every
//! service of the run, and 200 of them took most of the 20 s a 100-follower run took to start);
//! the participant asks the kernel for a SIGKILL when that parent goes, and leaves at once if it
//! has already gone. A `formation run` that `formation bench` starts dies with the benchmark the
//! same way.

/// The environment variable holding the pid of the process a participant dies with.
pub const DIE_WITH: &str = "FORMATION_DIE_WITH";

/// Arranges for this process to be killed when the process named in [`DIE_WITH`] (its parent)
/// dies; exits if that has already happened. Without the variable (a participant started by
/// hand) it does nothing.
pub fn die_with_parent() {
    let Some(parent) = std::env::var(DIE_WITH)
        .ok()
        .and_then(|p| p.parse::<i32>().ok())
    else {
        return;
    };
    if nix::sys::prctl::set_pdeathsig(nix::sys::signal::Signal::SIGKILL).is_err() {
        return;
    }
    // the parent died before the request took effect: nobody will signal us
    if nix::unistd::getppid().as_raw() != parent {
        std::process::exit(1);
    }
}
