//! What was logged, and the viewer layout (blueprint) built from it.

use rerun::blueprint::{
    Blueprint, ContainerLike, Horizontal, Spatial2DView, Spatial3DView, Tabs, TextDocumentView,
    Vertical,
};
use rerun::{EntityPath, EntityPathPart};

/// What was logged: for the summary line and the viewer layout.
#[derive(Debug, Default)]
pub(crate) struct Logged {
    pub(crate) views: Vec<LoggedView>,
    /// Text documents: entity path and tab title.
    pub(crate) texts: Vec<(EntityPath, String)>,
    pub(crate) points: usize,
}

#[derive(Debug)]
pub(crate) struct LoggedView {
    /// The pinhole entity (`<prefix>/cams/<id>`).
    pub(crate) entity: EntityPath,
    /// Tab title: the view id, after the folder name in a demo folder.
    pub(crate) label: String,
    pub(crate) image: bool,
    pub(crate) depth: bool,
    pub(crate) confidence: bool,
}

impl Logged {
    /// The viewer layout: the 3D scene (cameras, their images, the fused clouds) on the left; on
    /// the right one row of tabs (one per view) for the images, one for the depth maps, one for
    /// the confidence maps and one for the configs. Without it the viewer gives each of the
    /// three pictures of every view a grid cell of its own, and the 3D view a small one.
    pub(crate) fn blueprint(&self) -> Blueprint {
        let tabs = |child: &str, has: &dyn Fn(&LoggedView) -> bool| -> Vec<ContainerLike> {
            self.views
                .iter()
                .filter(|v| has(v))
                .map(|v| {
                    Spatial2DView::new(format!("{child} {}", v.label))
                        .with_origin(v.entity.clone())
                        .with_contents([format!("$origin/{child}")])
                        .into()
                })
                .collect()
        };
        let mut rows: Vec<ContainerLike> = [
            ("images", tabs("image", &|v| v.image)),
            ("depth maps", tabs("depth", &|v| v.depth)),
            ("confidence", tabs("confidence", &|v| v.confidence)),
        ]
        .into_iter()
        .filter(|(_, views)| !views.is_empty())
        .map(|(name, views)| Tabs::new(views).with_name(name).into())
        .collect();
        if !self.texts.is_empty() {
            let docs = self.texts.iter().map(|(path, title)| {
                TextDocumentView::new(title.clone())
                    .with_origin(path.clone())
                    .into()
            });
            rows.push(Tabs::new(docs).with_name("configs").into());
        }
        // The depth maps, back-projected by the viewer, would bury the fused cloud (and the
        // confidence would cover the image on each camera's image plane): in 3D they are left
        // out, the viewer adds them back on request.
        let mut contents = vec!["+ $origin/**".to_string()];
        for v in &self.views {
            for child in ["depth", "confidence"] {
                contents.push(format!("- {}/{child}", v.entity));
            }
        }
        let scene: ContainerLike = Spatial3DView::new("3D")
            .with_origin("world")
            .with_contents(contents)
            .into();
        if rows.is_empty() {
            return Blueprint::new(scene);
        }
        Blueprint::new(
            Horizontal::new([scene, Vertical::new(rows).into()]).with_column_shares([3.0, 2.0]),
        )
    }
}

/// An entity path from unescaped parts (folder names may hold any character).
pub(crate) fn entity(parts: &[&str]) -> EntityPath {
    EntityPath::new(parts.iter().map(|p| EntityPathPart::new(*p)).collect())
}
