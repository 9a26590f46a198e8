"""TRL's SFTTrainer on an ``export --to hf`` folder, with a tiny randomly initialised
LLaVA-style or Qwen2-VL-style model built here (nothing from a hub), for a few steps on
CPU (run by the trainers venv's interpreter: ``python sft_tiny.py HF_EXPORT_DIR OUT_DIR
STEPS llava|qwen2vl``).

The tokenizer is a word-level one trained on the export's own text, with the model's
image tokens; the processors are transformers' (``LlavaProcessor``: CLIP image processor
at 32 px, patch 8, 16 tokens per image; ``Qwen2VLProcessor``: 56 x 56 px, 4 tokens per
image), whose chat templates write each image block of a turn where the block stands.
Both processors check that the prompts hold as many image tokens as images are passed
(the check an export with a literal ``<image>`` in its text failed). Qwen2-VL's processor
wants a video processor, which needs torchvision (not installable beside the CPU torch):
an image-only subclass leaves it out. Prints one JSON line: steps, losses, images per
example.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import datasets
import transformers
from tokenizers import Tokenizer, models, pre_tokenizers, trainers
from transformers import (
    CLIPImageProcessor,
    CLIPVisionConfig,
    LlamaConfig,
    LlavaConfig,
    LlavaForConditionalGeneration,
    LlavaProcessor,
    PreTrainedTokenizerFast,
    Qwen2VLConfig,
    Qwen2VLForConditionalGeneration,
    Qwen2VLProcessor,
)
from transformers.models.qwen2_vl.configuration_qwen2_vl import (
    Qwen2VLTextConfig,
    Qwen2VLVisionConfig,
)
from transformers.processing_utils import ProcessorMixin
from trl import SFTConfig, SFTTrainer

BASE = ["<pad>", "<unk>", "<s>", "</s>"]
LLAVA_IMAGE = "<image>"
QWEN_TOKENS = ["<|vision_start|>", "<|image_pad|>", "<|vision_end|>", "<|video_pad|>"]
TINY_TEXT = {"hidden_size": 32, "intermediate_size": 64, "num_hidden_layers": 1}
TINY_TEXT |= {"num_attention_heads": 2, "num_key_value_heads": 2, "max_position_embeddings": 4096}


def _template(image: str) -> str:
    """A chat template writing ``image`` for each image block, where it stands."""
    return (
        "{% for m in messages %}{{ m['role'] }}: "
        "{% if m['content'] is string %}{{ m['content'] }}{% else %}"
        "{% for c in m['content'] %}{% if c['type'] == 'image' %}" + image + ""
        "{% elif c['type'] == 'text' %}{{ c['text'] }}{% endif %}{% endfor %}{% endif %}"
        "</s>\n{% endfor %}"
    )


def _texts(ds) -> list[str]:
    out = []
    for row in ds:
        for m in row["messages"]:
            out += [c["text"] for c in m["content"] if c["type"] == "text" and c["text"]]
    return out


def _tokenizer(ds, specials: list[str]) -> PreTrainedTokenizerFast:
    tok = Tokenizer(models.WordLevel(unk_token="<unk>"))
    tok.pre_tokenizer = pre_tokenizers.Sequence(
        [pre_tokenizers.WhitespaceSplit(), pre_tokenizers.Punctuation()]
    )
    tok.train_from_iterator(_texts(ds), trainers.WordLevelTrainer(special_tokens=BASE + specials))
    fast = PreTrainedTokenizerFast(
        tokenizer_object=tok,
        pad_token="<pad>",
        unk_token="<unk>",
        bos_token="<s>",
        eos_token="</s>",
    )
    fast.add_special_tokens({"additional_special_tokens": specials})
    return fast


def _llava(ds):
    tokenizer = _tokenizer(ds, [LLAVA_IMAGE])
    processor = LlavaProcessor(
        image_processor=CLIPImageProcessor(
            size={"shortest_edge": 32}, crop_size={"height": 32, "width": 32}
        ),
        tokenizer=tokenizer,
        patch_size=8,
        vision_feature_select_strategy="default",
        chat_template=_template(LLAVA_IMAGE),
        image_token=LLAVA_IMAGE,
        num_additional_image_tokens=1,
    )
    vision = CLIPVisionConfig(
        hidden_size=32,
        intermediate_size=64,
        num_hidden_layers=1,
        num_attention_heads=2,
        image_size=32,
        patch_size=8,
    )
    text = LlamaConfig(vocab_size=len(tokenizer), pad_token_id=tokenizer.pad_token_id, **TINY_TEXT)
    config = LlavaConfig(
        vision_config=vision,
        text_config=text,
        image_token_id=tokenizer.convert_tokens_to_ids(LLAVA_IMAGE),
        vision_feature_select_strategy="default",
        vision_feature_layer=-1,
    )
    return LlavaForConditionalGeneration(config), processor


class _ImageOnlyQwen2VLProcessor(Qwen2VLProcessor):
    """Qwen2-VL's processor without its video processor (which needs torchvision)."""

    def __init__(self, image_processor=None, tokenizer=None, chat_template=None, **kwargs):
        self.image_token, self.video_token = "<|image_pad|>", "<|video_pad|>"
        self.image_token_id = tokenizer.convert_tokens_to_ids(self.image_token)
        self.video_token_id = tokenizer.convert_tokens_to_ids(self.video_token)
        ProcessorMixin.__init__(self, image_processor, tokenizer, chat_template=chat_template)


def _qwen2vl(ds):
    tokenizer = _tokenizer(ds, QWEN_TOKENS)
    image_cls = getattr(transformers, "Qwen2VLImageProcessorPil", None)
    image_cls = image_cls or transformers.Qwen2VLImageProcessor
    image_processor = image_cls(
        min_pixels=56 * 56, max_pixels=56 * 56, patch_size=14, merge_size=2, temporal_patch_size=2
    )
    processor = _ImageOnlyQwen2VLProcessor(
        image_processor=image_processor,
        tokenizer=tokenizer,
        chat_template=_template("<|vision_start|><|image_pad|><|vision_end|>"),
    )
    ids = {t: tokenizer.convert_tokens_to_ids(t) for t in QWEN_TOKENS}
    text = Qwen2VLTextConfig(
        vocab_size=len(tokenizer),
        pad_token_id=tokenizer.pad_token_id,
        rope_scaling={"type": "mrope", "mrope_section": [2, 3, 3]},
        **TINY_TEXT,
    )
    vision = Qwen2VLVisionConfig(
        depth=1,
        embed_dim=32,
        hidden_size=32,
        num_heads=2,
        mlp_ratio=2,
        patch_size=14,
        spatial_merge_size=2,
        temporal_patch_size=2,
        in_channels=3,
    )
    config = Qwen2VLConfig(
        text_config=text,
        vision_config=vision,
        image_token_id=ids["<|image_pad|>"],
        video_token_id=ids["<|video_pad|>"],
        vision_start_token_id=ids["<|vision_start|>"],
        vision_end_token_id=ids["<|vision_end|>"],
    )
    return Qwen2VLForConditionalGeneration(config), processor


def main() -> None:
    export, out = Path(sys.argv[1]), Path(sys.argv[2])
    steps, kind = int(sys.argv[3]), sys.argv[4]
    # A cache of its own: datasets' shared cache can hand back an earlier export's table.
    train = datasets.load_dataset(str(export), cache_dir=str(out / "datasets"))["train"]
    model, processor = {"llava": _llava, "qwen2vl": _qwen2vl}[kind](train)
    args = SFTConfig(
        output_dir=str(out),
        max_steps=steps,
        per_device_train_batch_size=2,
        learning_rate=1e-3,
        logging_steps=1,
        save_strategy="no",
        report_to="none",
        use_cpu=True,
        max_length=None,
    )
    trainer = SFTTrainer(model=model, args=args, train_dataset=train, processing_class=processor)
    result = trainer.train()
    losses = [e["loss"] for e in trainer.state.log_history if "loss" in e]
    if result.global_step != steps or not losses or not all(math.isfinite(v) for v in losses):
        raise SystemExit(f"training did not run {steps} finite steps: {trainer.state.log_history}")
    images = sorted({len(r["images"]) for r in train})
    print(json.dumps({"steps": result.global_step, "losses": losses, "images_per_example": images}))


if __name__ == "__main__":
    main()
