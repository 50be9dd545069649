"""Tiny models with random weights, built from small configs and saved with save_pretrained,
so the backends' real loading and calling code runs offline (no hub, no downloads)."""

from __future__ import annotations

from pathlib import Path


def byte_vocab() -> dict[str, int]:
    """A byte-level BPE vocabulary with no merges (every byte is a token, also with the
    end-of-word suffix), plus the start and end tokens: enough for a CLIP tokenizer."""
    from transformers.convert_slow_tokenizer import bytes_to_unicode

    syms = list(bytes_to_unicode().values())
    vocab = {"<|startoftext|>": 0, "<|endoftext|>": 1}
    for s in syms + [s + "</w>" for s in syms]:
        vocab.setdefault(s, len(vocab))
    return vocab


def tiny_sd_components(in_channels: int = 4) -> dict:
    """UNet, VAE, CLIP text encoder, tokenizer and scheduler of a tiny Stable Diffusion."""
    import torch
    from diffusers import AutoencoderKL, DDIMScheduler, UNet2DConditionModel
    from transformers import CLIPTextConfig, CLIPTextModel, CLIPTokenizer

    torch.manual_seed(0)
    tokenizer = CLIPTokenizer(vocab=byte_vocab(), merges=[], model_max_length=16)
    text = CLIPTextModel(CLIPTextConfig(
        bos_token_id=0, eos_token_id=1, pad_token_id=1, hidden_size=16, intermediate_size=24,
        num_attention_heads=2, num_hidden_layers=1, vocab_size=len(tokenizer),
        max_position_embeddings=16))  # fmt: skip
    unet = UNet2DConditionModel(
        block_out_channels=(8, 16), layers_per_block=1, sample_size=8, in_channels=in_channels,
        out_channels=4, down_block_types=("DownBlock2D", "CrossAttnDownBlock2D"),
        up_block_types=("CrossAttnUpBlock2D", "UpBlock2D"), cross_attention_dim=16,
        norm_num_groups=4, attention_head_dim=4)  # fmt: skip
    vae = AutoencoderKL(
        block_out_channels=[8, 8], in_channels=3, out_channels=3, latent_channels=4,
        down_block_types=["DownEncoderBlock2D", "DownEncoderBlock2D"],
        up_block_types=["UpDecoderBlock2D", "UpDecoderBlock2D"], norm_num_groups=4)  # fmt: skip
    sched = DDIMScheduler(beta_start=0.00085, beta_end=0.012, beta_schedule="scaled_linear",
                          clip_sample=False, set_alpha_to_one=False, steps_offset=1)  # fmt: skip
    return {"unet": unet, "vae": vae, "text_encoder": text, "tokenizer": tokenizer,
            "scheduler": sched, "safety_checker": None, "feature_extractor": None,
            "requires_safety_checker": False}  # fmt: skip


def save_tiny_sd(folder: Path) -> Path:
    from diffusers import StableDiffusionPipeline

    pipe = StableDiffusionPipeline(**tiny_sd_components())
    pipe.save_pretrained(str(folder), safe_serialization=True)
    return folder


def save_tiny_instruct_pix2pix(folder: Path) -> Path:
    from diffusers import StableDiffusionInstructPix2PixPipeline

    comps = tiny_sd_components(in_channels=8)
    StableDiffusionInstructPix2PixPipeline(**comps).save_pretrained(str(folder),
                                                                   safe_serialization=True)  # fmt: skip
    return folder


def save_tiny_sam(folder: Path) -> Path:
    """A tiny SamModel + SamProcessor (image size 64)."""
    import torch
    from transformers import (
        SamConfig,
        SamImageProcessor,
        SamMaskDecoderConfig,
        SamModel,
        SamProcessor,
        SamPromptEncoderConfig,
        SamVisionConfig,
    )

    torch.manual_seed(0)
    vision = SamVisionConfig(hidden_size=16, intermediate_size=32, num_hidden_layers=1,
                             num_attention_heads=2, output_channels=16, image_size=64,
                             patch_size=8, global_attn_indexes=[0], window_size=0,
                             mlp_dim=32, num_pos_feats=8)  # fmt: skip
    prompt = SamPromptEncoderConfig(hidden_size=16, image_size=64, patch_size=8,
                                    mask_input_channels=4)  # fmt: skip
    decoder = SamMaskDecoderConfig(hidden_size=16, mlp_dim=32, num_hidden_layers=1,
                                   num_attention_heads=2, iou_head_hidden_dim=16)  # fmt: skip
    model = SamModel(SamConfig(vision_config=vision.to_dict(), prompt_encoder_config=prompt
                               .to_dict(), mask_decoder_config=decoder.to_dict()))  # fmt: skip
    model.save_pretrained(str(folder), safe_serialization=True)
    proc = SamProcessor(SamImageProcessor(size={"longest_edge": 64}, pad_size={"height": 64,
                                                                             "width": 64}))  # fmt: skip
    proc.save_pretrained(str(folder))
    return folder


def save_tiny_depth_anything(folder: Path, metric: bool = False) -> Path:
    """A tiny DepthAnythingForDepthEstimation (a 1-layer DINOv2 backbone) + its processor."""
    import torch
    from transformers import (
        DepthAnythingConfig,
        DepthAnythingForDepthEstimation,
        Dinov2Config,
        DPTImageProcessor,
    )

    torch.manual_seed(0)
    backbone = Dinov2Config(hidden_size=16, num_hidden_layers=4, num_attention_heads=2,
                            intermediate_size=32, image_size=56, patch_size=14,
                            out_features=["stage1", "stage2", "stage3", "stage4"],
                            reshape_hidden_states=False, apply_layernorm=True)  # fmt: skip
    cfg = DepthAnythingConfig(backbone_config=backbone.to_dict(), reassemble_hidden_size=16,
                              neck_hidden_sizes=[8, 8, 8, 8], fusion_hidden_size=8,
                              head_hidden_size=8, patch_size=14,
                              depth_estimation_type="metric" if metric else "relative",
                              max_depth=20)  # fmt: skip
    DepthAnythingForDepthEstimation(cfg).save_pretrained(str(folder), safe_serialization=True)
    DPTImageProcessor(size={"height": 56, "width": 56}, keep_aspect_ratio=False,
                      ensure_multiple_of=14, do_pad=False).save_pretrained(str(folder))  # fmt: skip
    return folder


def save_tiny_qwen_image(folder: Path) -> Path:
    """A tiny QwenImagePipeline: a 2-layer Qwen2.5-VL text encoder, a byte-level Qwen2
    tokenizer, the Qwen-Image VAE and a 2-layer MMDiT (the diffusers test's sizes)."""
    import torch
    from diffusers import (
        AutoencoderKLQwenImage,
        FlowMatchEulerDiscreteScheduler,
        QwenImagePipeline,
        QwenImageTransformer2DModel,
    )
    from transformers import Qwen2_5_VLConfig, Qwen2_5_VLForConditionalGeneration, Qwen2Tokenizer

    torch.manual_seed(0)
    transformer = QwenImageTransformer2DModel(
        patch_size=2, in_channels=16, out_channels=4, num_layers=2, attention_head_dim=16,
        num_attention_heads=3, joint_attention_dim=16, guidance_embeds=False,
        axes_dims_rope=(8, 4, 4))  # fmt: skip
    vae = AutoencoderKLQwenImage(base_dim=24, z_dim=4, dim_mult=[1, 2, 4], num_res_blocks=1,
                                 temperal_downsample=[False, True], latents_mean=[0.0] * 4,
                                 latents_std=[1.0] * 4)  # fmt: skip
    config = Qwen2_5_VLConfig(
        text_config={"hidden_size": 16, "intermediate_size": 16, "num_hidden_layers": 2,
                     "num_attention_heads": 2, "num_key_value_heads": 2,
                     "rope_scaling": {"mrope_section": [1, 1, 2], "rope_type": "default",
                                      "type": "default"}, "rope_theta": 1000000.0},
        vision_config={"depth": 2, "hidden_size": 16, "intermediate_size": 16, "num_heads": 2,
                       "out_hidden_size": 16},
        hidden_size=16, vocab_size=1024, vision_end_token_id=1001, vision_start_token_id=1000,
        vision_token_id=1002)  # fmt: skip
    text = Qwen2_5_VLForConditionalGeneration(config).eval()
    vocab = byte_vocab()
    vocab["<|endoftext|>"] = vocab.pop("<|endoftext|>", len(vocab))
    tokenizer = Qwen2Tokenizer(vocab=vocab, merges=[])
    pipe = QwenImagePipeline(transformer=transformer, vae=vae,
                             scheduler=FlowMatchEulerDiscreteScheduler(), text_encoder=text,
                             tokenizer=tokenizer)  # fmt: skip
    pipe.save_pretrained(str(folder), safe_serialization=True)
    return folder


def save_tiny_sdxl(folder: Path) -> Path:
    """A tiny StableDiffusionXLPipeline: two CLIP text encoders (the second with a
    projection), the text-time conditioned UNet, the tiny VAE."""
    import torch
    from diffusers import StableDiffusionXLPipeline, UNet2DConditionModel
    from transformers import (
        CLIPTextConfig,
        CLIPTextModel,
        CLIPTextModelWithProjection,
        CLIPTokenizer,
    )

    base = tiny_sd_components()
    torch.manual_seed(0)
    unet = UNet2DConditionModel(
        block_out_channels=(8, 16), layers_per_block=1, sample_size=8, in_channels=4,
        out_channels=4, down_block_types=("DownBlock2D", "CrossAttnDownBlock2D"),
        up_block_types=("CrossAttnUpBlock2D", "UpBlock2D"), cross_attention_dim=32,
        norm_num_groups=4, attention_head_dim=4, use_linear_projection=True,
        addition_embed_type="text_time", addition_time_embed_dim=8,
        projection_class_embeddings_input_dim=6 * 8 + 16)  # fmt: skip
    tok = CLIPTokenizer(vocab=byte_vocab(), merges=[], model_max_length=16)
    cfg = CLIPTextConfig(bos_token_id=0, eos_token_id=1, pad_token_id=1, hidden_size=16,
                         intermediate_size=24, num_attention_heads=2, num_hidden_layers=1,
                         vocab_size=len(tok), max_position_embeddings=16, projection_dim=16)  # fmt: skip
    pipe = StableDiffusionXLPipeline(vae=base["vae"], text_encoder=CLIPTextModel(cfg),
                                     text_encoder_2=CLIPTextModelWithProjection(cfg),
                                     tokenizer=tok, tokenizer_2=tok, unet=unet,
                                     scheduler=base["scheduler"])  # fmt: skip
    pipe.save_pretrained(str(folder), safe_serialization=True)
    return folder
