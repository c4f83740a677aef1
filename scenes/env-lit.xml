<!-- Objects of several materials under a uniform sky (constant environment)
     and a sun (directional light), on a diffuse ground. -->
<scene version="3.0.0">
    <default name="spp" value="16"/>
    <default name="res_x" value="256"/>
    <default name="res_y" value="192"/>

    <integrator type="timebound">
        <integer name="max_depth" value="6"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="45"/>
        <transform name="to_world">
            <lookat origin="0, 2.2, 5.5" target="0, 0.5, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="$spp"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="$res_x"/>
            <integer name="height" value="$res_y"/>
            <string name="pixel_format" value="rgba"/>
            <rfilter type="box"/>
        </film>
    </sensor>

    <emitter type="constant">
        <rgb name="radiance" value="0.6, 0.7, 0.9"/>
    </emitter>
    <emitter type="directional">
        <vector name="direction" x="0.5" y="-1" z="-0.4"/>
        <rgb name="irradiance" value="2.0, 1.8, 1.5"/>
    </emitter>

    <shape type="rectangle">
        <transform name="to_world">
            <rotate x="1" angle="-90"/>
            <scale value="6"/>
        </transform>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.5, 0.5, 0.45"/>
        </bsdf>
    </shape>
    <shape type="sphere">
        <point name="center" x="-1.3" y="0.6" z="0"/>
        <float name="radius" value="0.6"/>
        <bsdf type="plastic">
            <rgb name="diffuse_reflectance" value="0.1, 0.3, 0.7"/>
        </bsdf>
    </shape>
    <shape type="sphere">
        <point name="center" x="0" y="0.6" z="-0.4"/>
        <float name="radius" value="0.6"/>
        <bsdf type="roughconductor">
            <string name="material" value="Au"/>
            <float name="alpha" value="0.2"/>
        </bsdf>
    </shape>
    <shape type="cube">
        <transform name="to_world">
            <rotate y="1" angle="30"/>
            <scale value="0.5"/>
            <translate x="1.4" y="0.5" z="0.2"/>
        </transform>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.7, 0.2, 0.2"/>
        </bsdf>
    </shape>
</scene>
