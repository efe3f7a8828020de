//! The task's tracking/returning phase, decided by the client from the cursor position, as the Unity
//! client's `TaskPhase` (`unity_client/Runtime/Core/Trajectories.cs`) does: tracking until the cursor
//! comes within `reach` of the curve's end, then returning until it comes within `reach` of the start.
//! One deliberate addition: a pass can only end once the cursor has been more than `2 × reach` from the
//! end since it began ("armed"), so a closed curve (end = start) does not end its pass at the first
//! sample. For open curves whose start lies farther than `2 × reach` from the end this is exactly the C#
//! rule. Pure: positions in, phase out.

use iart_core::curves::Curve;
use iart_core::V3;

/// Default reach (mm): the Unity sample task's `reachMm`, and the simulated patient's own arrival radius.
pub const DEFAULT_REACH_MM: f64 = 5.0;

/// The phase state machine (see the module doc).
#[derive(Debug, Clone, PartialEq)]
pub struct TaskPhase {
    /// The curve's first point: returning ends here.
    start: V3,
    /// The curve's last point: tracking ends here.
    end: V3,
    /// Arrival radius (mm).
    reach: f64,
    /// Tracking (true) or returning (false).
    tracking: bool,
    /// The cursor has left the end's neighbourhood since this pass began, so reaching the end ends it.
    armed: bool,
    /// Completed tracking passes.
    laps: u32,
}

impl TaskPhase {
    /// Tracking `curve` from its start, with arrival radius `reach_mm`.
    pub fn new(curve: &Curve, reach_mm: f64) -> TaskPhase {
        let (start, end) = (curve.start(), curve.end());
        TaskPhase {
            start,
            end,
            reach: reach_mm,
            tracking: true,
            armed: start.metric_distance(&end) > 2.0 * reach_mm,
            laps: 0,
        }
    }

    /// True while tracking, false while returning to the start.
    pub fn tracking(&self) -> bool {
        self.tracking
    }

    /// Completed tracking passes.
    pub fn laps(&self) -> u32 {
        self.laps
    }

    /// Update with the cursor position (non-finite positions are ignored); returns [`Self::tracking`].
    /// At most one transition per call, as in the C# client.
    pub fn update(&mut self, cursor: V3) -> bool {
        if !cursor.iter().all(|c| c.is_finite()) {
            return self.tracking;
        }
        let to_end = cursor.metric_distance(&self.end);
        if self.tracking {
            if !self.armed && to_end > 2.0 * self.reach {
                self.armed = true;
            }
            if self.armed && to_end <= self.reach {
                self.tracking = false;
                self.laps += 1;
            }
        } else if cursor.metric_distance(&self.start) <= self.reach {
            self.tracking = true;
            self.armed = to_end > 2.0 * self.reach;
        }
        self.tracking
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use iart_core::curves::build;

    fn curve(name: &str) -> Curve {
        build(name, &[] as &[(&str, f64)]).unwrap()
    }

    #[test]
    fn open_curve_tracks_to_the_end_then_returns_to_the_start() {
        let c = curve("line");
        let mut p = TaskPhase::new(&c, 5.0);
        assert!(p.update(c.start()));
        let mid = c.point_at(c.length() / 2.0);
        assert!(p.update(mid));
        assert!(!p.update(c.end()), "reaching the end starts the return");
        assert_eq!(p.laps(), 1);
        assert!(!p.update(mid), "still returning half way back");
        assert!(p.update(c.start()), "reaching the start starts a new pass");
        assert!(p.update(mid));
        assert_eq!(p.laps(), 1);
    }

    #[test]
    fn closed_curve_does_not_end_its_pass_at_the_start() {
        let c = curve("circle");
        let mut p = TaskPhase::new(&c, 5.0);
        for _ in 0..3 {
            assert!(
                p.update(c.start()),
                "at the start of a loop, before leaving it"
            );
        }
        assert!(p.update(c.point_at(c.length() / 2.0)));
        assert!(!p.update(c.end()), "back at the end after going round");
        assert_eq!(p.laps(), 1);
        assert!(
            p.update(c.start()),
            "the start is the end: the next pass begins at once"
        );
        assert!(
            p.update(c.start()),
            "and is not ended until the cursor leaves again"
        );
        assert_eq!(p.laps(), 1);
    }

    #[test]
    fn nan_positions_are_ignored() {
        let c = curve("line");
        let mut p = TaskPhase::new(&c, 5.0);
        assert!(p.update(V3::new(f64::NAN, 0.0, 0.0)));
        p.update(c.end());
        assert!(!p.update(V3::repeat(f64::NAN)));
    }
}
