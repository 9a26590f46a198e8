"""WOD-E2E (Waymo Open Dataset end-to-end driving) read without TensorFlow."""
