name: raysplit
display_name: raysplit
# The reader and the dock widget of raysplit (pip install 'raysplit[napari]').
contributions:
  commands:
    - id: raysplit.get_reader
      title: Open a volume with raysplit
      python_name: raysplit.napari._reader:get_reader
    - id: raysplit.render_widget
      title: raysplit exact render
      python_name: raysplit.napari._widget:RenderWidget
  readers:
    - command: raysplit.get_reader
      accepts_directories: true
      filename_patterns: ["*.nrrd", "*.nhdr", "*.nii", "*.nii.gz", "*.hdr", "*.img", "*.tif", "*.tiff", "*.npy", "*.raw", "*.cvol", "*.dat", "*.dcm", "*.json"]
  widgets:
    - command: raysplit.render_widget
      display_name: exact render
