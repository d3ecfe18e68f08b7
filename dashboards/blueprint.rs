//! The Rerun blueprint sent with every recording (compiled into `unstuck-recorder`, which
//! includes this file as its `blueprint` module): the viewer opens on
//!
//! ```text
//! ┌──────────────────────┬───────────────────────────────────────────────┐
//! │                      │ joint velocities: tabs j1 … j7                │
//! │  3D arm + EE path    │   q̇_MPC, q̇_NS, q̇_ref, measured q̇ (Fig. 5)  │
//! │  (arm/**)            ├───────────────────────┬───────────────────────┤
//! │                      │ EE position x,y,z (m) │ EE ZYX angles (rad)   │
//! ├──────────────────────┼───────────────────────┴───────────────────────┤
//! │ events (TextLog)     │ tabs: friction dispersion per joint (Fig. 8), │
//! │                      │ friction estimate, joint positions, mode,     │
//! │                      │ deadlines, plans                              │
//! └──────────────────────┴───────────────────────────────────────────────┘
//! ```
//!
//! The entity names are the recorder's (see `services/recorder/README.md`).

use rerun::blueprint::{
    BarChartView, Blueprint, BlueprintActivation, ContainerLike, Horizontal, Spatial2DView,
    Spatial3DView, Tabs, TextLogView, TimePanel, TimeSeriesView, Vertical,
};

/// Number of joints shown per-joint tabs for.
const JOINTS: usize = 7;

/// The stack's layout (see the module docs).
pub fn blueprint() -> Blueprint {
    let velocity_tabs: Vec<ContainerLike> = (1..=JOINTS)
        .map(|j| {
            TimeSeriesView::new(format!("j{j} velocity (rad/s)"))
                .with_origin(format!("joints/j{j}/dq"))
                .into()
        })
        .collect();
    let position_tabs: Vec<ContainerLike> = (1..=JOINTS)
        .map(|j| {
            TimeSeriesView::new(format!("j{j} position (rad)"))
                .with_origin(format!("joints/j{j}/q"))
                .into()
        })
        .collect();
    let dispersion_tabs: Vec<ContainerLike> = (1..=JOINTS)
        .map(|j| {
            BarChartView::new(format!("j{j} friction std per velocity bin (Nm)"))
                .with_origin(format!("friction/j{j}/std"))
                .into()
        })
        .collect();

    let arm = Spatial3DView::new("arm and end-effector path").with_origin("arm");
    let ee = Horizontal::new([
        TimeSeriesView::new("end-effector position (m)")
            .with_origin("ee/position")
            .into(),
        TimeSeriesView::new("end-effector ZYX angles (rad)")
            .with_origin("ee/orientation")
            .into(),
    ]);
    let lower_tabs = Tabs::new([
        Tabs::new(dispersion_tabs)
            .with_name("friction dispersion (Fig. 8)")
            .into(),
        TimeSeriesView::new("friction estimate τ̂_fric (Nm)")
            .with_origin("friction/estimate")
            .into(),
        Tabs::new(position_tabs).with_name("joint positions").into(),
        TimeSeriesView::new("mode (0 trajectory, 1 admittance)")
            .with_origin("mode")
            .into(),
        TimeSeriesView::new("deadline misses")
            .with_origin("deadlines")
            .into(),
        Spatial2DView::new("plans: q over the knots (s, rad)")
            .with_origin("plans")
            .into(),
    ])
    .with_name("friction, positions, mode, deadlines, plans");

    let root = Horizontal::new([
        Vertical::new([
            arm.into(),
            TextLogView::new("events").with_origin("events").into(),
        ])
        .with_row_shares([3.0, 1.0])
        .into(),
        Vertical::new([
            Tabs::new(velocity_tabs)
                .with_name("joint velocities (Fig. 5)")
                .into(),
            ee.into(),
            lower_tabs.into(),
        ])
        .into(),
    ])
    .with_column_shares([2.0, 3.0]);

    Blueprint::new(root)
        .with_auto_views(false)
        .with_time_panel(TimePanel::new().with_timeline(super::TIMELINE))
}

/// Send the layout with the recording (make it the active and the default one).
pub fn send(rec: &rerun::RecordingStream) -> rerun::RecordingStreamResult<()> {
    blueprint().send(
        rec,
        BlueprintActivation {
            make_active: true,
            make_default: true,
        },
    )
}
