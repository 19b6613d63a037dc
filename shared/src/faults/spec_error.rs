//! Why a fault's text (a flag's or a TOML string) is refused.

/// Why a fault's text is refused; each carries the text at fault.
#[derive(Debug, thiserror::Error)]
pub enum SpecError {
    /// `#N` with no whole `N`.
    #[error("{0:?}: #N needs a whole number")]
    Count(String),
    /// `P%` with no number `P`.
    #[error("{0:?}: P% needs a number")]
    Percent(String),
    /// `P%` outside (0, 100].
    #[error("{0:?}: the percentage must be in (0, 100]")]
    PercentRange(String),
    /// A target of none of the forms.
    #[error("{0:?} is not ID[,ID...], #N, P% or region(X0..X1,Y0..Y1)")]
    Target(String),
    /// A chaos spec not of the form `KIND:RATE[:FOR]`.
    #[error("{0:?} is not KIND:RATE[:FOR]: kill:RATE, or pause, mute, deaf or sensor-freeze :RATE:FOR, RATE a probability in [0, 1], FOR >= 1 ticks")]
    Chaos(String),
    /// A region not of the form `region(X0..X1,Y0..Y1)` with finite X0 < X1, Y0 < Y1.
    #[error("{0:?} is not region(X0..X1,Y0..Y1) with finite X0 < X1 and Y0 < Y1")]
    Region(String),
    /// A kill with no `@`.
    #[error("{0:?} is not TARGET@TICK (e.g. 3@200, #5@200, 50%@400)")]
    Kill(String),
    /// A kill whose tick is not whole.
    #[error("{0:?}: TICK must be a whole number")]
    KillTick(String),
    /// A pause not of the form `TARGET@TICK+DURATION`.
    #[error("{0:?} is not TARGET@TICK+DURATION (e.g. 7@100+50)")]
    Pause(String),
}
