//! The 13 cell categories of the paper's Table I, and the cell state they are read from.
//!
//! A cell's local perception is [`Local::Empty`], [`Local::Occupied`] or [`Local::Occluded`];
//! for Occupied and Occluded cells three flags refine it (`DESIGN.md`, "Table I, read as cell
//! states"). The table's numbering 1..=13 lives only in [`Category::table_id`] and
//! [`Category::from_table_id`].

use serde::{Deserialize, Serialize};

/// What the vehicle's own sensors say about a cell.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
pub enum Local {
    /// No detected object in the cell, and the cell is not in shadow.
    #[default]
    Empty,
    /// A locally detected object's centre lies in the cell.
    Occupied,
    /// Not Occupied, and hidden behind nearer detected objects (see the module
    /// [`crate::projection`] for the exact rule).
    Occluded,
}

/// Everything the projection knows about one cell in one tick.
///
/// Any combination of fields is a valid value; [`CellState::category`] maps it onto Table I, so a
/// combination the table excludes cannot come out of the projection.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
pub struct CellState {
    /// Local perception.
    pub local: Local,
    /// A BSM (or a CPM, which carries the sender's station data) is received from a vehicle
    /// located in the cell.
    pub bsm: bool,
    /// A CPM is received from a vehicle located in the cell.
    pub cpm: bool,
    /// A received CPM reports an object located in the cell.
    pub cpm_object: bool,
}

impl CellState {
    /// The Table I category of this cell.
    ///
    /// Empty ignores the flags (Table I has one Empty row). A CPM sender counts as a BSM sender,
    /// because a CPM carries the sender's station data; hence "CPM without BSM" never appears.
    pub fn category(&self) -> Category {
        let bsm = self.bsm || self.cpm;
        let (cpm, obj) = (self.cpm, self.cpm_object);
        match self.local {
            Local::Empty => Category::Empty,
            Local::Occupied => match (bsm, cpm, obj) {
                (false, _, false) => Category::Occupied,
                (false, _, true) => Category::OccupiedCpmObject,
                (true, false, false) => Category::OccupiedBsm,
                (true, false, true) => Category::OccupiedBsmCpmObject,
                (true, true, false) => Category::OccupiedBsmCpm,
                (true, true, true) => Category::OccupiedBsmCpmCpmObject,
            },
            Local::Occluded => match (bsm, cpm, obj) {
                (false, _, false) => Category::Occluded,
                (false, _, true) => Category::OccludedCpmObject,
                (true, false, false) => Category::OccludedBsm,
                (true, false, true) => Category::OccludedBsmCpmObject,
                (true, true, false) => Category::OccludedBsmCpm,
                (true, true, true) => Category::OccludedBsmCpmCpmObject,
            },
        }
    }
}

/// A cell category of Table I, named by what it means.
///
/// `Bsm` = a BSM sender is in the cell, `Cpm` = a CPM sender is in the cell, `CpmObject` = a
/// received CPM reports an object in the cell.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
pub enum Category {
    /// Table I id 1.
    #[default]
    Empty,
    /// Id 2: occupied, no V2X information.
    Occupied,
    /// Id 3: occupied, an object from a CPM.
    OccupiedCpmObject,
    /// Id 4: occupied, a BSM sender.
    OccupiedBsm,
    /// Id 5: occupied, a BSM sender and an object from a CPM.
    OccupiedBsmCpmObject,
    /// Id 6: occupied, a CPM sender.
    OccupiedBsmCpm,
    /// Id 7: occupied, a CPM sender and an object from a CPM.
    OccupiedBsmCpmCpmObject,
    /// Id 8: occluded, no V2X information.
    Occluded,
    /// Id 9: occluded, an object from a CPM.
    OccludedCpmObject,
    /// Id 10: occluded, a BSM sender.
    OccludedBsm,
    /// Id 11: occluded, a BSM sender and an object from a CPM.
    OccludedBsmCpmObject,
    /// Id 12: occluded, a CPM sender.
    OccludedBsmCpm,
    /// Id 13: occluded, a CPM sender and an object from a CPM.
    OccludedBsmCpmCpmObject,
}

impl Category {
    /// All categories in Table I order (`ALL[i].table_id() == i + 1`).
    pub const ALL: [Category; 13] = [
        Category::Empty,
        Category::Occupied,
        Category::OccupiedCpmObject,
        Category::OccupiedBsm,
        Category::OccupiedBsmCpmObject,
        Category::OccupiedBsmCpm,
        Category::OccupiedBsmCpmCpmObject,
        Category::Occluded,
        Category::OccludedCpmObject,
        Category::OccludedBsm,
        Category::OccludedBsmCpmObject,
        Category::OccludedBsmCpm,
        Category::OccludedBsmCpmCpmObject,
    ];

    /// The category's number in Table I, 1..=13 (the one place the numbering is kept).
    pub const fn table_id(self) -> u8 {
        match self {
            Category::Empty => 1,
            Category::Occupied => 2,
            Category::OccupiedCpmObject => 3,
            Category::OccupiedBsm => 4,
            Category::OccupiedBsmCpmObject => 5,
            Category::OccupiedBsmCpm => 6,
            Category::OccupiedBsmCpmCpmObject => 7,
            Category::Occluded => 8,
            Category::OccludedCpmObject => 9,
            Category::OccludedBsm => 10,
            Category::OccludedBsmCpmObject => 11,
            Category::OccludedBsmCpm => 12,
            Category::OccludedBsmCpmCpmObject => 13,
        }
    }

    /// The category with Table I number `id`, or `None` outside 1..=13.
    pub fn from_table_id(id: u8) -> Option<Category> {
        Category::ALL.iter().copied().find(|c| c.table_id() == id)
    }

    /// The canonical cell state this category stands for (its Table I row).
    pub fn meaning(self) -> CellState {
        let (local, bsm, cpm, cpm_object) = match self {
            Category::Empty => (Local::Empty, false, false, false),
            Category::Occupied => (Local::Occupied, false, false, false),
            Category::OccupiedCpmObject => (Local::Occupied, false, false, true),
            Category::OccupiedBsm => (Local::Occupied, true, false, false),
            Category::OccupiedBsmCpmObject => (Local::Occupied, true, false, true),
            Category::OccupiedBsmCpm => (Local::Occupied, true, true, false),
            Category::OccupiedBsmCpmCpmObject => (Local::Occupied, true, true, true),
            Category::Occluded => (Local::Occluded, false, false, false),
            Category::OccludedCpmObject => (Local::Occluded, false, false, true),
            Category::OccludedBsm => (Local::Occluded, true, false, false),
            Category::OccludedBsmCpmObject => (Local::Occluded, true, false, true),
            Category::OccludedBsmCpm => (Local::Occluded, true, true, false),
            Category::OccludedBsmCpmCpmObject => (Local::Occluded, true, true, true),
        };
        CellState {
            local,
            bsm,
            cpm,
            cpm_object,
        }
    }
}
