"""One router per resource: health, models, predictions, and the Open Inference Protocol."""
