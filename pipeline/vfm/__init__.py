"""Export public segmentation models into the superpixel ONNX contract (`superflow-pipeline export-vfm`).

Light to import: torch and transformers are imported only by the modules that build and export a
model (`segformer`, `clipseg`, `export`), so the pipeline never needs them at run time.

    labels    the Cityscapes-19 -> nuScenes-16 table (SegFormer's vocabulary)
    prompts   the CLIPSeg text prompts per nuScenes-16 class (several phrasings each)
    weights   where weights come from: a Hugging Face folder, a hub id, or random init
    segformer, clipseg   build the model and wrap it as image -> logits
    export    export, check (contract, torch vs onnxruntime), write model + sidecar atomically
"""
