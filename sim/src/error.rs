use thiserror::Error;

#[derive(Debug, Error)]
pub enum SimError {
    #[error(transparent)]
    Spec(#[from] dexdiff_core::SpecError),
    #[error("robot model {path}: {message}")]
    Robot { path: String, message: String },
    #[error("MuJoCo could not compile the scene: {0}")]
    Compile(String),
    #[error("renderer: {0}")]
    Render(String),
    #[error("{0}")]
    Other(String),
}
