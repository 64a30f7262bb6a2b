"""Learning: training the models, audio augmentation, reference recordings, personalisation."""
