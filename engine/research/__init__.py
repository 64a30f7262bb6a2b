"""Research code the extension never imports (dataset loaders, paper evaluation, metrics): not shipped."""
