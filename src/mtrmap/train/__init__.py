"""Training: a generic loop with exact resume and DDP, the teacher task, distillation."""
