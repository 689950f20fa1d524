"""CLIPSeg (transformers' `CLIPSegForImageSegmentation`) with its text prompts baked in.

The prompts of `prompts.PROMPTS` are encoded once, at export time, into the (P, projection_dim)
conditional embeddings; the exported graph holds those as a constant and runs only the vision encoder
and the light decoder: image (B, 3, S, S) -> ``logits`` (B, P, S, S), one map per prompt. The
decoder reshapes its tokens into a square grid, so the input must be square (S a multiple of the
patch size); the backend resizes every image to it.

Tokens: with weights (a folder or hub id) the model's own CLIP tokenizer is used, and it must be
there (a folder needs the tokenizer files `save_pretrained` of the processor writes). A random-init
model has no tokenizer vocabulary, so its prompts are turned into ids by hashing each word into the
random model's vocabulary (`hashed_token_ids`); the sidecar says which was used.
"""

from __future__ import annotations

import hashlib
import logging
import re
from collections.abc import Sequence
from pathlib import Path

import torch
from transformers import AutoTokenizer, CLIPSegConfig, CLIPSegForImageSegmentation

from superflow.pipeline.base.errors import ExportError
from superflow.pipeline.vfm.prompts import prompt_vocabulary
from superflow.pipeline.vfm.segformer import BuiltModel
from superflow.pipeline.vfm.weights import WeightSource, load_pretrained

logger = logging.getLogger(__name__)

MODEL_TYPE = "clipseg"
DEFAULT_INPUT_SIZE = (352, 352)  # CLIPSeg's training size
MEAN = (0.485, 0.456, 0.406)  # CIDAS/clipseg-rd64-refined's preprocessor_config; a folder's file wins
STD = (0.229, 0.224, 0.225)
HASHED_TOKENIZER = "hashed-words (random-init: no tokenizer vocabulary)"
_TINY_VOCAB = 1000


class ClipSegPromptLogits(torch.nn.Module):
    """image (B, 3, S, S) normalised RGB -> logits (B, P, S, S), one map per baked-in prompt."""

    def __init__(self, model: CLIPSegForImageSegmentation, conditional: torch.Tensor, *, interpolate: bool) -> None:
        super().__init__()
        self.vision = model.clip.vision_model
        self.decoder = model.decoder
        self.extract_layers = list(model.extract_layers)
        self.interpolate = interpolate
        self.register_buffer("conditional", conditional.detach().clone())

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        out = self.vision(pixel_values=image, output_hidden_states=True, interpolate_pos_encoding=self.interpolate)
        prompts = self.conditional.shape[0]
        # hidden_states[0] is the patch embedding, so layer i is at i + 1 (as CLIPSeg's own forward).
        activations = [out.hidden_states[i + 1].repeat_interleave(prompts, dim=0) for i in self.extract_layers]
        conditional = self.conditional.repeat(image.shape[0], 1)
        logits = self.decoder(activations, conditional).logits
        return logits.reshape(image.shape[0], prompts, logits.shape[-2], logits.shape[-1])


def random_config(*, tiny: bool, image_size: int) -> CLIPSegConfig:
    """CLIPSeg-rd64 sizes (ViT-B/16), or a tiny one (hidden 32, 3 vision layers, 1 text layer)."""
    if not tiny:
        return CLIPSegConfig()
    text = dict(hidden_size=32, intermediate_size=64, num_hidden_layers=1, num_attention_heads=2,
                vocab_size=_TINY_VOCAB, max_position_embeddings=16, bos_token_id=_TINY_VOCAB - 2,
                eos_token_id=_TINY_VOCAB - 1, pad_token_id=0)
    vision = dict(hidden_size=32, intermediate_size=64, num_hidden_layers=3, num_attention_heads=2,
                  image_size=image_size, patch_size=16)
    return CLIPSegConfig(text_config=text, vision_config=vision, projection_dim=16, reduce_dim=16,
                         extract_layers=[0, 1, 2], decoder_num_attention_heads=2, decoder_intermediate_size=32)


def hashed_token_ids(prompts: Sequence[str], config: CLIPSegConfig) -> tuple[torch.Tensor, torch.Tensor]:
    """Deterministic (P, L) token ids and attention mask without a tokenizer vocabulary.

    Each lower-cased word maps to 1 + (SHA-256 of the word mod (vocab - 3)), between the text
    config's bos and eos tokens, padded with its pad token to its maximum length.
    """
    text = config.text_config
    vocab, length = int(text.vocab_size), int(text.max_position_embeddings)
    rows = []
    for prompt in prompts:
        words = re.findall(r"[a-z0-9]+", prompt.lower())
        ids = [1 + int(hashlib.sha256(w.encode()).hexdigest()[:8], 16) % (vocab - 3) for w in words]
        rows.append([int(text.bos_token_id), *ids[: length - 2], int(text.eos_token_id)])
    ids = torch.full((len(rows), length), int(text.pad_token_id), dtype=torch.long)
    mask = torch.zeros((len(rows), length), dtype=torch.long)
    for i, row in enumerate(rows):
        ids[i, : len(row)] = torch.tensor(row)
        mask[i, : len(row)] = 1
    return ids, mask


_TOKENIZER_FILES = (("tokenizer.json",), ("vocab.json", "merges.txt"))


def _tokenize(prompts: Sequence[str], source: WeightSource, max_length: int) -> tuple[torch.Tensor, torch.Tensor, str]:
    folder = Path(source.location)
    if source.kind == "folder" and not any(all((folder / f).is_file() for f in files) for files in _TOKENIZER_FILES):
        # Checked by hand: AutoTokenizer would otherwise build an empty tokenizer without complaint.
        raise ExportError(
            f"weights folder {folder} has no CLIP tokenizer files (tokenizer.json, or vocab.json + merges.txt) to "
            "encode the prompts; save the processor beside the model: "
            "CLIPSegProcessor.from_pretrained(ID).save_pretrained(DIR)"
        )
    try:
        tokenizer = AutoTokenizer.from_pretrained(source.location, local_files_only=source.kind == "folder")
    except (OSError, ValueError, TypeError) as error:
        raise ExportError(
            f"{source.location}: no CLIP tokenizer to encode the prompts ({error}); save the processor beside the "
            "model: CLIPSegProcessor.from_pretrained(ID).save_pretrained(DIR)"
        ) from error
    tokens = tokenizer(list(prompts), padding="max_length", truncation=True, return_tensors="pt",
                       max_length=min(max_length, int(tokenizer.model_max_length)))
    return tokens["input_ids"], tokens["attention_mask"], f"{type(tokenizer).__name__} from {source.location}"


def build_clipseg(source: WeightSource, *, tiny: bool, input_size: tuple[int, int]) -> BuiltModel:
    """The wrapped model with its prompts baked in, vocabulary = prompts, classes = their classes.

    Raises:
        ExportError: non-square or misaligned input size, weights or tokenizer missing or wrong.
    """
    height, width = input_size
    if source.kind == "random-init":
        torch.manual_seed(int(source.seed or 0))
        model = CLIPSegForImageSegmentation(random_config(tiny=tiny, image_size=height)).eval()
        model_id = f"clipseg-{'tiny' if tiny else 'rd64'}"
    else:
        model = load_pretrained(CLIPSegForImageSegmentation, source, MODEL_TYPE)
        model_id = source.location
    patch = int(model.config.vision_config.patch_size)
    if height != width or height % patch:
        raise ExportError(f"clipseg needs a square input whose side is a multiple of its patch size {patch}, "
                          f"got --input-size {height}x{width}; try --input-size 352x352")
    prompts, classes = prompt_vocabulary()
    if source.kind == "random-init":
        ids, mask = hashed_token_ids(prompts, model.config)
        tokenizer = HASHED_TOKENIZER
    else:
        ids, mask, tokenizer = _tokenize(prompts, source, int(model.config.text_config.max_position_embeddings))
    with torch.no_grad():
        conditional = model.get_conditional_embeddings(batch_size=len(prompts), input_ids=ids, attention_mask=mask)
    interpolate = height != int(model.config.vision_config.image_size)
    module = ClipSegPromptLogits(model, conditional, interpolate=interpolate).eval()
    return BuiltModel(module, prompts, classes, model_id, {"tokenizer": tokenizer}, model)
