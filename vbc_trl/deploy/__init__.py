"""What runs in a robot's control loop once a policy is exported (``vbc-export``): the
controller's description (``controller.json``) and ``ServoController``, which turns each
cycle's measurement into a twist with the exported policy (ONNX, through onnxruntime) and the
servo law; and the check of an export's files before they are used (``model_check``). numpy,
onnx and onnxruntime only: nothing here imports torch or TorchRL."""
