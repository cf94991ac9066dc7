//! The messages that let a person see the simulated robot: geometry_msgs poses and
//! transforms, `tf2_msgs/TFMessage` for `/tf`, and `visualization_msgs/MarkerArray` (with what
//! a `Marker` carries: `std_msgs/ColorRGBA`, `builtin_interfaces/Duration`,
//! `sensor_msgs/CompressedImage`, `visualization_msgs/UVCoordinate` and `MeshFile`).
//!
//! Quaternions here are ROS's: `x, y, z, w` in that field order (MuJoCo writes `w` first;
//! the conversion lives with the pose math in sim_bridge, not here). The texts the drift test
//! checks these against are the Kilted files, copied verbatim into `definitions/`
//! (`tf2_msgs/TFMessage` is its one line).

use serde::{Deserialize, Serialize};

use crate::{Header, RosType};

/// `builtin_interfaces/msg/Duration`: a signed span of time.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Duration {
    /// Whole seconds (any `int32`).
    pub sec: i32,
    /// Nanoseconds past `sec`, in `0..1_000_000_000`.
    pub nanosec: u32,
}

/// `geometry_msgs/msg/Vector3`: a direction or a per-axis size (a marker's `scale`), in m.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    /// x component.
    pub x: f64,
    /// y component.
    pub y: f64,
    /// z component.
    pub z: f64,
}

impl Vector3 {
    /// The vector `(x, y, z)`.
    pub fn new(x: f64, y: f64, z: f64) -> Self {
        Self { x, y, z }
    }
}

/// `geometry_msgs/msg/Point`: a position, in m.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Point {
    /// x coordinate.
    pub x: f64,
    /// y coordinate.
    pub y: f64,
    /// z coordinate.
    pub z: f64,
}

/// `geometry_msgs/msg/Quaternion`: an orientation, `x, y, z, w` (ROS order; the definition's
/// default, and [`Quaternion::default`], is the identity `w = 1`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    /// i component.
    pub x: f64,
    /// j component.
    pub y: f64,
    /// k component.
    pub z: f64,
    /// Real part.
    pub w: f64,
}

impl Default for Quaternion {
    /// The identity rotation, as the `.msg` defaults (`w 1`) say.
    fn default() -> Self {
        Self {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }
    }
}

/// `geometry_msgs/msg/Pose`: a position and an orientation.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Where the frame's origin is.
    pub position: Point,
    /// How the frame is turned.
    pub orientation: Quaternion,
}

/// `geometry_msgs/msg/Transform`: where a child frame sits in its parent frame.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Transform {
    /// The child origin in parent coordinates, m.
    pub translation: Vector3,
    /// The child axes in parent coordinates.
    pub rotation: Quaternion,
}

/// `geometry_msgs/msg/TransformStamped`: one edge of the tf tree, from `header.frame_id`
/// (parent) to `child_frame_id`, valid at `header.stamp`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TransformStamped {
    /// `stamp`: when the transform holds; `frame_id`: the parent frame.
    pub header: Header,
    /// The frame this transform places.
    pub child_frame_id: String,
    /// The child frame's pose in the parent frame.
    pub transform: Transform,
}

/// `tf2_msgs/msg/TFMessage`: what `/tf` and `/tf_static` carry.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TFMessage {
    /// One entry per child frame.
    pub transforms: Vec<TransformStamped>,
}

/// `std_msgs/msg/ColorRGBA`: a colour, each channel in `[0, 1]`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct ColorRGBA {
    /// Red.
    pub r: f32,
    /// Green.
    pub g: f32,
    /// Blue.
    pub b: f32,
    /// Opacity (1 opaque).
    pub a: f32,
}

impl ColorRGBA {
    /// From MuJoCo's `rgba` array.
    pub fn from_array([r, g, b, a]: [f32; 4]) -> Self {
        Self { r, g, b, a }
    }
}

/// `sensor_msgs/msg/CompressedImage`: a JPEG or PNG buffer (a marker's texture; empty in what
/// egtqc sends).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CompressedImage {
    /// `stamp` of acquisition, `frame_id` of the optical frame.
    pub header: Header,
    /// E.g. `jpeg` or `png`.
    pub format: String,
    /// The compressed bytes.
    pub data: Vec<u8>,
}

/// `visualization_msgs/msg/UVCoordinate`: where a vertex lies in a marker's texture.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct UVCoordinate {
    /// Horizontal ratio in `[0, 1]`.
    pub u: f32,
    /// Vertical ratio in `[0, 1]`.
    pub v: f32,
}

/// `visualization_msgs/msg/MeshFile`: a mesh sent inside the message
/// (`mesh_resource: embedded://NAME`); empty in what egtqc sends.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MeshFile {
    /// File name, whose extension tells the viewer the format.
    pub filename: String,
    /// The file's bytes.
    pub data: Vec<u8>,
}

/// `visualization_msgs/msg/Marker`: one shape for RViz or Foxglove, drawn in `header.frame_id`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Marker {
    /// `frame_id`: the frame `pose` is in; `stamp`: when (with `frame_locked`, viewers follow
    /// the frame instead).
    pub header: Header,
    /// Namespace; `(ns, id)` names the marker, so a later one with the same pair replaces it.
    pub ns: String,
    /// Id within `ns`.
    pub id: i32,
    /// Shape: one of the `Marker::CUBE`, ... constants.
    #[serde(rename = "type")]
    pub type_: i32,
    /// [`Marker::ADD`] (add or replace), [`Marker::DELETE`] or [`Marker::DELETEALL`].
    pub action: i32,
    /// The shape's centre and orientation in the header's frame.
    pub pose: Pose,
    /// Full extents along the shape's axes, m (a sphere's diameter, a cube's edges).
    pub scale: Vector3,
    /// Colour and opacity.
    pub color: ColorRGBA,
    /// How long the viewer keeps it; zero: until replaced or deleted.
    pub lifetime: Duration,
    /// Whether viewers re-transform it into its frame every frame (needed for shapes fixed
    /// to a moving body).
    pub frame_locked: bool,
    /// Vertices of the list and strip types.
    pub points: Vec<Point>,
    /// Per-point colours (empty, or one per point).
    pub colors: Vec<ColorRGBA>,
    /// A texture URI, or `embedded://NAME` for [`Marker::texture`].
    pub texture_resource: String,
    /// An embedded texture.
    pub texture: CompressedImage,
    /// Texture coordinates, one per point.
    pub uv_coordinates: Vec<UVCoordinate>,
    /// The text of a `TEXT_VIEW_FACING` marker.
    pub text: String,
    /// A mesh URI (`package://`, `file://`, `embedded://NAME`) of a `MESH_RESOURCE` marker.
    pub mesh_resource: String,
    /// An embedded mesh.
    pub mesh_file: MeshFile,
    /// Whether a mesh keeps its own materials rather than `color`.
    pub mesh_use_embedded_materials: bool,
}

impl Marker {
    /// An arrow.
    pub const ARROW: i32 = 0;
    /// A box; `scale` is its edge lengths.
    pub const CUBE: i32 = 1;
    /// A sphere or, with unequal `scale`, an ellipsoid; `scale` is its diameters.
    pub const SPHERE: i32 = 2;
    /// A cylinder along its z axis; `scale` is the x, y diameters and the height.
    pub const CYLINDER: i32 = 3;
    /// A connected line through `points`.
    pub const LINE_STRIP: i32 = 4;
    /// Line segments between pairs of `points`.
    pub const LINE_LIST: i32 = 5;
    /// A cube at each of `points`.
    pub const CUBE_LIST: i32 = 6;
    /// A sphere at each of `points`.
    pub const SPHERE_LIST: i32 = 7;
    /// A dot at each of `points`.
    pub const POINTS: i32 = 8;
    /// `text`, facing the viewer.
    pub const TEXT_VIEW_FACING: i32 = 9;
    /// The mesh at `mesh_resource`.
    pub const MESH_RESOURCE: i32 = 10;
    /// Triangles from consecutive triples of `points`.
    pub const TRIANGLE_LIST: i32 = 11;
    /// Arrows along `points`.
    pub const ARROW_STRIP: i32 = 12;
    /// Add the marker, or replace the one of the same `(ns, id)`.
    pub const ADD: i32 = 0;
    /// Same as [`Marker::ADD`].
    pub const MODIFY: i32 = 0;
    /// Remove the marker of this `(ns, id)`.
    pub const DELETE: i32 = 2;
    /// Remove every marker (of `ns`, if given).
    pub const DELETEALL: i32 = 3;
}

/// `visualization_msgs/msg/MarkerArray`: several markers in one message.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MarkerArray {
    /// The markers, applied in order.
    pub markers: Vec<Marker>,
}

ros_types! {
    Duration => "builtin_interfaces/msg/Duration",
    Vector3 => "geometry_msgs/msg/Vector3",
    Point => "geometry_msgs/msg/Point",
    Quaternion => "geometry_msgs/msg/Quaternion",
    Pose => "geometry_msgs/msg/Pose",
    Transform => "geometry_msgs/msg/Transform",
    TransformStamped => "geometry_msgs/msg/TransformStamped",
    TFMessage => "tf2_msgs/msg/TFMessage",
    ColorRGBA => "std_msgs/msg/ColorRGBA",
    CompressedImage => "sensor_msgs/msg/CompressedImage",
    UVCoordinate => "visualization_msgs/msg/UVCoordinate",
    MeshFile => "visualization_msgs/msg/MeshFile",
    Marker => "visualization_msgs/msg/Marker",
    MarkerArray => "visualization_msgs/msg/MarkerArray",
}
