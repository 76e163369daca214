"""
NIDM and the baselines in PyTorch: models, training, checkpoints and prediction.

Modules: `policy` (the begin/act interface), `idm_layer`, `nidm`, `baselines`, `registry`
(model name -> class), `scene` and `objective` (rollouts and losses), `batches`, `train`,
`checkpoint` and `predict`. Nothing here imports rclpy.
"""
