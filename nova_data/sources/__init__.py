"""Sources: read real on-disk datasets and yield typed log objects (nova_data.log_objects)."""
