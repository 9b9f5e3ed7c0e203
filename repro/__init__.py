"""repro: reproduction package for "Minimal Embodiment Enables Efficient Learning of Number Concepts in Robot".

Data flows one way: simulate -> dataset on disk (the real data's format) -> training cache -> DataModule ->
LightningModule -> MLflow -> analyses -> paper_figures/.
"""

__version__ = "0.1.0"
