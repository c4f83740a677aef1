<!-- Mitsuba's Cornell box (mi.cornell_box()), written out as XML, rendered
     with the timebound integrator. -->
<scene version="3.0.0">
    <default name="spp" value="64"/>
    <default name="res" value="256"/>

    <integrator type="timebound">
        <integer name="max_depth" value="8"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="39.3077"/>
        <string name="fov_axis" value="smaller"/>
        <float name="near_clip" value="0.001"/>
        <float name="far_clip" value="100"/>
        <transform name="to_world">
            <matrix value="-1 0 0 0  0 1 0 0  0 0 -1 3.9  0 0 0 1"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="$spp"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="$res"/>
            <integer name="height" value="$res"/>
            <string name="pixel_format" value="rgb"/>
            <string name="component_format" value="float32"/>
            <rfilter type="gaussian"/>
        </film>
    </sensor>

    <bsdf type="diffuse" id="white">
        <rgb name="reflectance" value="0.885809, 0.698859, 0.666422"/>
    </bsdf>
    <bsdf type="diffuse" id="green">
        <rgb name="reflectance" value="0.105421, 0.37798, 0.076425"/>
    </bsdf>
    <bsdf type="diffuse" id="red">
        <rgb name="reflectance" value="0.570068, 0.0430135, 0.0443706"/>
    </bsdf>

    <shape type="rectangle" id="light">
        <transform name="to_world">
            <matrix value="0.23 0 0 0  0 -8.30516e-09 -0.19 0.99  0 0.19 -8.30516e-09 0.01  0 0 0 1"/>
        </transform>
        <ref id="white"/>
        <emitter type="area">
            <rgb name="radiance" value="18.387, 13.9873, 6.75357"/>
        </emitter>
    </shape>
    <shape type="rectangle" id="floor">
        <transform name="to_world">
            <matrix value="1 0 0 0  0 -4.37114e-08 1 -1  0 -1 -4.37114e-08 0  0 0 0 1"/>
        </transform>
        <ref id="white"/>
    </shape>
    <shape type="rectangle" id="ceiling">
        <transform name="to_world">
            <matrix value="1 0 0 0  0 -4.37114e-08 -1 1  0 1 -4.37114e-08 0  0 0 0 1"/>
        </transform>
        <ref id="white"/>
    </shape>
    <shape type="rectangle" id="back">
        <transform name="to_world">
            <matrix value="1 0 0 0  0 1 0 0  0 0 1 -1  0 0 0 1"/>
        </transform>
        <ref id="white"/>
    </shape>
    <shape type="rectangle" id="green-wall">
        <transform name="to_world">
            <matrix value="-4.37114e-08 0 -1 1  0 1 0 0  1 0 -4.37114e-08 0  0 0 0 1"/>
        </transform>
        <ref id="green"/>
    </shape>
    <shape type="rectangle" id="red-wall">
        <transform name="to_world">
            <matrix value="-4.37114e-08 0 1 -1  0 1 0 0  -1 0 -4.37114e-08 0  0 0 0 1"/>
        </transform>
        <ref id="red"/>
    </shape>
    <shape type="cube" id="small-box">
        <transform name="to_world">
            <matrix value="0.286891 0 -0.0877115 0.335  0 0.3 0 -0.7  0.0877115 0 0.286891 0.38  0 0 0 1"/>
        </transform>
        <ref id="white"/>
    </shape>
    <shape type="cube" id="large-box">
        <transform name="to_world">
            <matrix value="0.28491 0 0.0939491 -0.33  0 0.61 0 -0.4  -0.0939491 0 0.28491 -0.28  0 0 0 1"/>
        </transform>
        <ref id="white"/>
    </shape>
</scene>
