"""sketchfit: rough stick-figure sketches to 3D character poses, with suggestions while you draw.

The package follows the pipeline; a folder imports only from the folders before it
(``tests/test_layout.py`` checks it), and ``_private`` names stay inside their folder:

* ``errors``, ``config``, ``progress``: the exception family, strict settings files, a
  progress bar (used everywhere); ``cluster``: Dask clusters for batch fits and builds;
  ``threads``: torch's thread count for the command line and the app (one, measured);
  ``plugins``: importing the modules that ``--plugin`` and configs' ``plugins:`` name (they
  register refinement stages and mocap readers);
* ``core``: the canonical skeleton, its parts and joint limits, rotations, forward
  kinematics, poses (heading, limits, Euler <-> axis-angle);
* ``formats``: strict JSON, DESIGN.md's records (candidates, poses, results, truth), the
  sketch file, atomic writes;
* ``mocap``: motion files in (one module per format, BVH read and write; the table of
  readers by extension that loading and folder scans both read), joint maps, retargeting
  to the canonical skeleton;
* ``render``: frames (the database's image frame; ``CanvasFrame``, the one placement of
  figures on a canvas), views, hard and soft stick rasters, polylines, the part palette,
  contact sheets, the GLB mannequin;
* ``rig``: the user's character (a BVH or glTF rig): the canonical joints placed on it by a
  joint map or its names, a fitted pose put on it with its own rest pose, axes and units,
  and written back in its own format;
* ``descriptor``: the ARP descriptor, from rasters or raster-free; poses to descriptors;
* ``database``: build config and stages (as tasks, here or on Dask), pose selection, the
  table, storage, entries as poses, the LSH index, the compact first stage and the graph index
  of crowded parts the session uses;
* ``retrieval``: stroke-by-stroke partial matching (scale grid, scoring kernel, pruning,
  free-order parts, the session);
* ``refine``: the objective and the refinement stages (PSO, polish), depth alternatives,
  watching and stopping a running fit, dragging a joint (inverse kinematics);
* ``fitting``: the one fitter (sketch -> result), batch fitting, synthetic sketches,
  evaluation, overlays;
* ``ui``: the Gradio app (presets, the page state and its transitions, layout, handlers, the page's live calls,
  canvas.js); ``cli``: the command line;
* ``lab``: benchmark-only code (brute force, general LSH and its tuner), outside the
  product path.

Glossary of the letters in shapes and docstrings, one meaning each:

==========  ====================================================================
``B``       batch (poses, particles, images, queries)
``T``       frames of a motion
``J``       joints (16 canonical; a source skeleton's own count)
``K``       body parts (the 7 strokes)
``S``       segments of a stick figure (15), or seed poses where a docstring says so
``n``       samples (ink samples, points of a resampled polyline)
``N``       points of a polyline (a stroke's mouse samples)
``V``       views
``G``       scale radii of the retrieval session's grid
``H x W``   image height and width
``M x A``   ARP bins (rings x angular sectors: the paper's M x N); ``D = M A``
``P``       database entries (pose, view)
``Q``       database poses
``C``       candidates
``L, k``    LSH tables, functions per table
``R``       buckets probed per LSH table
``E``       entries picked by index (some of the P)
``F``       free angles of a pose (those a refinement or a drag may change)
``X``       features of the pose prior
``d``       components of the first stage's compact descriptors
``m``       bones of one part's chain
``w``       frames of a pose-selection window (DESIGN.md's F)
==========  ====================================================================

Conventions carried in names: ``*_px`` pixels, ``*_m`` metres, ``*_deg`` / ``*_rad``
angles, ``euler_xzy`` intrinsic XZY Euler angles indexed by axis (x, y, z),
``joints_camera`` / ``joints_canvas`` the frame a point is in.
"""

__version__ = "0.2.0"
