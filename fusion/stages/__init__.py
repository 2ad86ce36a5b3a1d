"""Built-in pipeline stages, one module each; :data:`fusion.pipeline.STAGES` imports a stage's
module when the stage is first looked up (every module of this package is a built-in stage)."""
