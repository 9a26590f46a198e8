"""Low-level container formats shared by sources and exporters (no TensorFlow, no protoc)."""
